"""A small selective state-space (Mamba) encoder in plain PyTorch, for CPU inference on short
token sequences (K = 4 deformable keyframes or T = 8 states).

Axis glossary (mamba-minimal's letters, the paper's symbols):
    b  batch (live tracks, or training windows)
    l  sequence length (tokens; K = 4 for DeformMamba, T = 8 for the plain Mamba)
    d  model width d' (`MambaConfig.d_model`)
    e  inner width d_inner = expand · d (the selective scan runs on e channels)
    n  SSM state size (`MambaConfig.d_state`, N in the paper)
    r  rank of the Δ projection (`dt_rank`)
    k  causal convolution width (`d_conv`)

One block (Gu & Dao 2023, Fig. 3), with x the block input of shape (b, l, d):
    (u, res) = in_proj(x)                        u, res: (b, l, e)
    u = SiLU(causal_depthwise_conv1d(u))         (b, l, e)
    (δ, B, C) = x_proj(u)                        δ: (b, l, r), B, C: (b, l, n)      — input dependent
    Δ = softplus(dt_proj(δ))                     (b, l, e)
    A = -exp(A_log)                              (n, e) stored, diagonal state matrix, negative real
    bilinear discretisation (the paper's eq.; with diagonal A every inverse is elementwise):
        Ā = (I - Δ/2 A)⁻¹ (I + Δ/2 A)            (b, l, e, n)  -> (1 + ΔA/2) / (1 - ΔA/2)
        B̄ = (I - Δ/2 A)⁻¹ Δ B                    (b, l, e, n)  -> Δ B / (1 - ΔA/2)
    scan: h_t = Ā_t ⊙ h_{t-1} + B̄_t u_t,   y_t = h_t C_t + D ⊙ u_t           h: (b, e, n), y: (b, l, e)
    out = out_proj(y ⊙ SiLU(res))                (b, l, d)
Layers are pre-norm residual: x = x + block(LayerNorm(x)).

Speed choices (DESIGN.md §1: per-op overhead dominates on this CPU): the scan is a Python loop
over l (4 or 8 steps) that discretises one step at a time, so no (b, l, e, n) temporaries; the
causal convolution is written as k shifted multiply-adds instead of nn.Conv1d with padding.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class MambaConfig:
    """d_model d', n_layers, d_state n, expand (e = expand · d), d_conv k; dt_rank r = ceil(d/16)."""

    d_model: int = 32
    n_layers: int = 3
    d_state: int = 8
    expand: int = 1  # e = d: speed choice, see bench/RESULTS_motion.md
    d_conv: int = 4
    dt_rank: int = field(default=0)  # 0 -> ceil(d_model / 16), filled in __post_init__

    def __post_init__(self) -> None:
        if self.dt_rank == 0:
            object.__setattr__(self, "dt_rank", math.ceil(self.d_model / 16))
        for name in ("d_model", "n_layers", "d_state", "expand", "d_conv", "dt_rank"):
            if getattr(self, name) < 1:
                raise ValueError(f"MambaConfig.{name} must be >= 1, got {getattr(self, name)}")

    @property
    def d_inner(self) -> int:
        return self.expand * self.d_model


def bilinear_discretize(delta: torch.Tensor, A: torch.Tensor, B: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Bilinear (Tustin) discretisation for a diagonal A, elementwise.

    delta (..., e, 1) or broadcastable, A (e, n), B (..., 1, n) -> (Ā, B̄) broadcast to (..., e, n):
        Ā = (1 + Δ A / 2) / (1 - Δ A / 2),   B̄ = Δ B / (1 - Δ A / 2)
    which is (I - Δ/2 A)⁻¹ (I + Δ/2 A) and (I - Δ/2 A)⁻¹ Δ B for A = diag(a).
    """
    half = 0.5 * delta * A  # (..., e, n)
    inv = 1.0 / (1.0 - half)  # (I - Δ/2 A)⁻¹
    return (1.0 + half) * inv, delta * B * inv


class MambaBlock(nn.Module):
    """One selective-SSM mixer: x (b, l, d) -> (b, l, d). See the module docstring."""

    def __init__(self, cfg: MambaConfig) -> None:
        super().__init__()
        self.cfg = cfg
        e, n, r, k = cfg.d_inner, cfg.d_state, cfg.dt_rank, cfg.d_conv
        self.in_proj = nn.Linear(cfg.d_model, 2 * e)
        # depthwise causal conv weights: conv_w[j] multiplies u shifted by (k - 1 - j) steps
        self.conv_w = nn.Parameter(torch.randn(k, e) / math.sqrt(k))  # (k, e)
        self.conv_b = nn.Parameter(torch.zeros(e))  # (e,)
        self.x_proj = nn.Linear(e, r + 2 * n, bias=False)
        self.dt_proj = nn.Linear(r, e)
        # Δ initialised log-uniformly in [1e-3, 1e-1] through the softplus bias (Mamba's init)
        dt = torch.exp(torch.rand(e) * (math.log(0.1) - math.log(1e-3)) + math.log(1e-3))
        with torch.no_grad():
            self.dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))
        # S4D-real init: A = -[1, 2, ..., n] per channel
        self.A_log = nn.Parameter(torch.log(torch.arange(1, n + 1, dtype=torch.float32))[:, None].repeat(1, e))  # (n, e)
        self.D = nn.Parameter(torch.ones(e))  # (e,)
        self.out_proj = nn.Linear(e, cfg.d_model)

    def causal_conv(self, u: torch.Tensor) -> torch.Tensor:
        """Depthwise causal conv1d as shifted multiply-adds: u (b, l, e) -> (b, l, e).

        out_t = b + Σ_j w[j] u_{t - (k-1-j)}  (terms before the sequence start are zero).
        """
        k = self.cfg.d_conv
        l = u.shape[1]
        up = F.pad(u, (0, 0, k - 1, 0))  # (b, l + k - 1, e), zeros before the first token
        out = torch.addcmul(self.conv_b, up[:, k - 1 :], self.conv_w[k - 1])  # shift 0   (b, l, e)
        for j in range(k - 1):
            out = torch.addcmul(out, up[:, j : j + l], self.conv_w[j])  # shift k - 1 - j
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        e, n, r = cfg.d_inner, cfg.d_state, cfg.dt_rank
        u, res = self.in_proj(x).split([e, e], dim=-1)  # (b, l, e) each
        u = F.silu(self.causal_conv(u))  # (b, l, e)
        dbc = self.x_proj(u)  # (b, l, r + 2n)
        delta, B, C = dbc.split([r, n, n], dim=-1)  # (b, l, r), (b, l, n), (b, l, n)
        delta = F.softplus(self.dt_proj(delta))  # (b, l, e)
        y = self.selective_scan(u, delta, B, C)  # (b, l, e)
        return self.out_proj(y * F.silu(res))  # (b, l, d)

    def selective_scan(self, u: torch.Tensor, delta: torch.Tensor, B: torch.Tensor, C: torch.Tensor) -> torch.Tensor:
        """u, delta (b, l, e); B, C (b, l, n) -> y (b, l, e).

        The bilinear step Ā h + B̄ u (see `bilinear_discretize`) is rearranged to need one division:
        with den = 1 - ΔA/2, Ā = 2/den - 1 and B̄ u = Δu B / den, so
            h_t = (2 h_{t-1} + Δ_t u_t B_t) / den_t - h_{t-1}.
        The state is laid out (b, n, e) — e innermost — so every broadcast and the sum over n run
        over contiguous e-vectors (about twice as fast on CPU as (b, e, n)).
        """
        l = u.shape[1]
        neg_half_A = 0.5 * torch.exp(self.A_log)  # -A/2 (n, e), A = -exp(A_log)
        den = 1.0 + delta[:, :, None, :] * neg_half_A  # 1 - ΔA/2                (b, l, n, e)
        dBu = B[..., None] * (delta * u)[:, :, None, :]  # Δ u B                  (b, l, n, e)
        h = torch.zeros_like(dBu[:, 0])  # (b, n, e), device/dtype of the input (trace-safe batch size)
        hs = []
        for t in range(l):
            h = torch.add(dBu[:, t], h, alpha=2.0) / den[:, t] - h  # h_t = Ā h_{t-1} + B̄ u_t   (b, n, e)
            hs.append(h)
        y = (torch.stack(hs, dim=1) * C[..., None]).sum(2)  # y_t = C_t · h_t       (b, l, e)
        return y + u * self.D  # + D u


class MambaEncoder(nn.Module):
    """n_layers pre-norm residual Mamba blocks and a final LayerNorm: z (b, l, d) -> (b, l, d)."""

    def __init__(self, cfg: MambaConfig) -> None:
        super().__init__()
        self.norms = nn.ModuleList(nn.LayerNorm(cfg.d_model) for _ in range(cfg.n_layers))
        self.blocks = nn.ModuleList(MambaBlock(cfg) for _ in range(cfg.n_layers))
        self.norm_f = nn.LayerNorm(cfg.d_model)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        for norm, block in zip(self.norms, self.blocks):
            z = z + block(norm(z))  # (b, l, d)
        return self.norm_f(z)


class MambaPredictor(nn.Module):
    """Plain Mamba predictor (the ablation without deformable offsets): tokens are all T states.

    x (b, T, f) normalised history (f = 8, or 10 conditioned) -> residual (b, 8) on the
    constant-velocity guess.
    """

    def __init__(self, cfg: MambaConfig, in_dim: int = 8) -> None:
        super().__init__()
        from dmtrack.motion.layers import StateHead, StateTokenizer

        self.tokenize = StateTokenizer(cfg.d_model, in_dim)
        self.encoder = MambaEncoder(cfg)
        self.head = StateHead(cfg.d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.encoder(self.tokenize(x))  # (b, T, d)
        return self.head(z[:, -1])  # (b, 8)
