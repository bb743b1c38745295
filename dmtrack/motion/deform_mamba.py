"""DeformMamba: learned deformable keyframes from the history, encoded by a Mamba encoder.

Axis glossary: b batch (tracks), t history steps (T = 8), k keyframes (K = 4), d width d', s = 8
state dimensions [cx, cy, a, h, vx, vy, va, vh] (normalised, dmtrack.motion.normalize), or s = 10
for a horizon-conditioned net (+ missing flag, log k per entry: dmtrack.motion.net.condition).

    O  = clamp((1 + 2m) sigmoid(MLP(flatten(X))) - m, 0, 1) · (T - 1)   (b, k)  offsets in [0, T - 1]
    x~_i = (1 - α_i) X[floor(o_i)] + α_i X[ceil(o_i)],  α_i = o_i - floor(o_i)          (b, k, s)
    Z  = LayerNorm(Linear(x~))                         (b, k, d)
    x_mam = Linear(z_last)  with z = MambaEncoder(Z)   (b, 8)   (a residual, see normalize.py)

The count T - 1 vs 64: DESIGN.md writes the MLP input as flatten(X[1:T]) with Linear(64, 64).
X[1:T] is read 1-indexed and inclusive, i.e. all T = 8 states X_1..X_T, so 8 states × 8 dims = 64
inputs; the offsets then index those T states 0-based, which is why they are scaled by T - 1 (the
largest index). The margin m = REACH (0.1) lets an offset reach the newest entry (T - 1) and the
oldest (0) at a finite MLP output: with a bare sigmoid they are only approached asymptotically
and the learned offsets stayed near their initialisation (issue 16). Offsets are sorted ascending so the tokens reach the causal scan in time order
(the last token is the most recent keyframe).

The interpolation is written as a hat-function weight matrix, W[i, t] = max(0, 1 - |o_i - t|), and
x~ = W X: for t = floor(o_i) the weight is 1 - α_i, for t = ceil(o_i) it is α_i, zero elsewhere —
exactly the formula above, differentiable in o_i (d x~/d o = X[ceil] - X[floor]), and a single bmm
instead of two gathers.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from dmtrack.motion.layers import STATE_DIM, StateHead, StateTokenizer
from dmtrack.motion.mamba import MambaConfig, MambaEncoder

REACH = 0.1  # m above: offsets saturate at the first and the newest entry, not before


def keyframe_weights(offsets: torch.Tensor, T: int) -> torch.Tensor:
    """Linear-interpolation weights: offsets (b, k) in [0, T-1] -> W (b, k, T), rows sum to 1."""
    steps = torch.arange(T, device=offsets.device, dtype=offsets.dtype)  # (T,)
    return torch.relu(1.0 - (offsets[..., None] - steps).abs())  # (b, k, T)


def interpolate_keyframes(X: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """x~_i = (1 - α) X[floor(o_i)] + α X[ceil(o_i)]: X (b, T, s), offsets (b, k) -> (b, k, s)."""
    return torch.bmm(keyframe_weights(offsets, X.shape[1]), X)  # (b, k, T) @ (b, T, s)


@dataclass(frozen=True)
class DeformConfig:
    """T history length, K keyframes, offset_hidden width of the offset MLP (64 in the paper)."""

    history_length: int = 8
    n_keyframes: int = 4
    offset_hidden: int = 64


class OffsetNet(nn.Module):
    """O = clamp((1 + 2m) sigmoid(MLP(flatten(X))) - m, 0, 1) · (T - 1), sorted: X (b, T, s) -> (b, k)."""

    def __init__(self, cfg: DeformConfig, in_dim: int = STATE_DIM) -> None:
        super().__init__()
        self.T = cfg.history_length
        self.mlp = nn.Sequential(
            nn.Linear(cfg.history_length * in_dim, cfg.offset_hidden),  # 8 × 8 = 64 -> 64 (8 × 10 conditioned)
            nn.ReLU(),
            nn.Linear(cfg.offset_hidden, cfg.n_keyframes),
        )
        # start with keyframes spread over the history, the last one at 0.95 (T - 1)
        with torch.no_grad():
            frac = (torch.linspace(0.2, 0.95, cfg.n_keyframes) + REACH) / (1 + 2 * REACH)
            self.mlp[2].bias.copy_(torch.log(frac / (1 - frac)))

    def forward(self, X: torch.Tensor) -> torch.Tensor:
        u = torch.sigmoid(self.mlp(X.flatten(1))) * (1 + 2 * REACH) - REACH
        o = u.clamp(0.0, 1.0) * (self.T - 1)  # (b, k)
        return torch.sort(o, dim=1).values  # (b, k) ascending: tokens in time order


class DeformMamba(nn.Module):
    """x (b, T, s) normalised history -> residual (b, 8) on the constant-velocity guess."""

    def __init__(self, mamba: MambaConfig, deform: DeformConfig, in_dim: int = STATE_DIM) -> None:
        super().__init__()
        self.offsets = OffsetNet(deform, in_dim)
        self.tokenize = StateTokenizer(mamba.d_model, in_dim)
        self.encoder = MambaEncoder(mamba)
        self.head = StateHead(mamba.d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        o = self.offsets(x)  # (b, k)
        keys = interpolate_keyframes(x, o)  # (b, k, 8)
        z = self.encoder(self.tokenize(keys))  # (b, k, d)
        return self.head(z[:, -1])  # (b, 8)
