"""Pieces every learned predictor shares: the state tokeniser and the 8-D prediction head.

Axis glossary: b batch (tracks), l tokens, t history steps (T = 8), d model width d'.
"""
from __future__ import annotations

import torch
from torch import nn

STATE_DIM = 8  # [cx, cy, a, h, vx, vy, va, vh], normalised (dmtrack.motion.normalize)
COND_DIM = STATE_DIM + 2  # + [missing, log k] per entry when the net is horizon-conditioned (net.condition)


class StateTokenizer(nn.Module):
    """Z = LayerNorm(Linear(x)): entries (b, l, f) -> tokens (b, l, d); f = 8, or 10 conditioned."""

    def __init__(self, d_model: int, in_dim: int = STATE_DIM) -> None:
        super().__init__()
        self.proj = nn.Linear(in_dim, d_model)
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(self.proj(x))  # (b, l, d)


class StateHead(nn.Module):
    """x = Linear(z_last): the last token (b, d) -> the 8-D residual on the constant-velocity guess.

    Zero-initialised, so an untrained predictor returns the constant-velocity guess itself.
    """

    def __init__(self, d_model: int) -> None:
        super().__init__()
        self.proj = nn.Linear(d_model, STATE_DIM)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def forward(self, z_last: torch.Tensor) -> torch.Tensor:
        return self.proj(z_last)  # (b, 8)
