"""MotionGate: per-dimension fusion of the Kalman prior and the learned prediction.

Axis glossary: b batch (tracks), s = 8 state dimensions, g gate width (64). All inputs are in
normalised units (dmtrack.motion.normalize).

    h      = GELU(Linear([x_kal, σ_kal, x_mam]))       (b, g)
    α      = sigmoid(Linear_α(h))                       (b, s)   weight of the Kalman prior
    σ_mam  = softplus(Linear_σ(h)) + ε                  (b, s)   the learned prediction's σ
    x_fuse = α x_kal + (1 - α) x_mam                    (b, s)
    σ_fuse = α σ_kal + (1 - α) σ_mam                    (b, s)

Fusion modes (`fuse`): "gate" as above; "average" α = 0.5 (σ from the same σ head); "none" the
learned prediction alone with the Kalman σ.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from dmtrack.motion.layers import STATE_DIM

FUSIONS = ("none", "average", "gate")


@dataclass(frozen=True)
class GateConfig:
    hidden: int = 64
    sigma_eps: float = 5e-3  # ε, normalised units (fraction of the box height)


class MotionGate(nn.Module):
    """(x_kal, σ_kal, x_mam) each (b, 8) -> (α (b, 8), σ_mam (b, 8))."""

    def __init__(self, cfg: GateConfig) -> None:
        super().__init__()
        self.eps = cfg.sigma_eps
        self.hidden = nn.Linear(3 * STATE_DIM, cfg.hidden)
        self.alpha = nn.Linear(cfg.hidden, STATE_DIM)
        self.sigma = nn.Linear(cfg.hidden, STATE_DIM)

    def forward(self, x_kal: torch.Tensor, sigma_kal: torch.Tensor, x_mam: torch.Tensor):
        h = F.gelu(self.hidden(torch.cat([x_kal, sigma_kal, x_mam], dim=-1)))  # (b, g)
        alpha = torch.sigmoid(self.alpha(h))  # (b, 8)
        sigma_mam = F.softplus(self.sigma(h)) + self.eps  # (b, 8)
        return alpha, sigma_mam


def fuse(fusion: str, x_kal, sigma_kal, x_mam, alpha, sigma_mam):
    """x_fuse, σ_fuse (b, 8) for fusion "none" | "average" | "gate" (alpha/sigma_mam may be None for "none")."""
    if fusion == "none":
        return x_mam, sigma_kal
    if fusion == "average":
        return 0.5 * (x_kal + x_mam), 0.5 * (sigma_kal + sigma_mam)
    if fusion == "gate":
        return alpha * x_kal + (1 - alpha) * x_mam, alpha * sigma_kal + (1 - alpha) * sigma_mam
    raise ValueError(f"unknown fusion {fusion!r}; valid: {', '.join(FUSIONS)}")
