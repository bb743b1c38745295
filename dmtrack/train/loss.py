"""The training loss (DESIGN.md §1.6), on normalised states (dmtrack.motion.normalize):

    L = w_l1 · L1(x^, x_gt) + w_nll · Σ_i (½ (x_i - x_gt,i)² / σ_i² + log σ_i)

L1 is the mean absolute error over the batch and the 8 dimensions; the NLL term is summed over the
8 dimensions and averaged over the batch. Paper weights: w_l1 = 1.0, w_nll = 0.2.
Training uses L on the gated output (x_fuse, σ_fuse) plus aux · L1(x_mam, x_gt), so the predictor
is also good on its own (fusion "none" / "average" read the same network).
"""
from __future__ import annotations

import torch


def motion_loss(x: torch.Tensor, sigma: torch.Tensor, target: torch.Tensor, w_l1: float = 1.0, w_nll: float = 0.2) -> torch.Tensor:
    """x, sigma, target (b, 8) -> scalar."""
    l1 = (x - target).abs().mean()
    nll = (0.5 * (x - target) ** 2 / sigma**2 + torch.log(sigma)).sum(-1).mean()
    return w_l1 * l1 + w_nll * nll
