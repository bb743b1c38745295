"""The training loss (DESIGN.md §1.6), on normalised states (dmtrack.motion.normalize):

    L = w_l1 · Σ_i |x_i - x_gt,i| + w_nll · Σ_i (½ (x_i - z_i)² / σ_i² + log σ_i)

both summed over the 8 dimensions and averaged over the batch (the paper's weighting, w_l1 = 1.0,
w_nll = 0.2: before issue 16 the L1 was a mean over the dimensions, which made the effective
weights 1 : 1.6). x_gt is the true state; z is the observation the prediction will gate (the
detection's box with the true velocity, dmtrack.train.windows `target_obs`), so σ learns the
spread of the next detection around the prediction, not of the ground truth.
Training uses L on the gated output (x_fuse, σ_fuse) plus aux · Σ L1(x_mam, x_gt), so the predictor
is also good on its own (fusion "none" / "average" read the same network).
"""
from __future__ import annotations

import torch


def l1(x: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Σ over the 8 dimensions of |x - target|, batch mean: (b, 8) -> scalar."""
    return (x - target).abs().sum(-1).mean()


def motion_loss(x: torch.Tensor, sigma: torch.Tensor, target: torch.Tensor, w_l1: float = 1.0, w_nll: float = 0.2,
                observed: torch.Tensor | None = None) -> torch.Tensor:
    """x, sigma, target, observed (b, 8) -> scalar; observed defaults to target (the NLL's z)."""
    z = target if observed is None else observed
    nll = (0.5 * (x - z) ** 2 / sigma**2 + torch.log(sigma)).sum(-1).mean()
    return w_l1 * l1(x, target) + w_nll * nll
