"""The torch network behind a learned motion model: a predictor (lstm | mamba | deform) + MotionGate.

Axis glossary: b batch (tracks), t history steps (T), s = 8 state dimensions; all normalised
(dmtrack.motion.normalize).

Horizon conditioning (`MotionNetConfig.conditioned`, issue 16): a lost track's history ends in
k - 1 coasted entries (the tracker's Kalman prediction on unmatched frames, dmtrack.motion.history)
and the state asked for lies k frames after its last observation. Every entry then carries two more
features, its missing flag m_t and log k (the same for all entries):

    X' = [X, m, log k]                    (b, T, 10)   condition(history, missing, since)

so one forward pass predicts any lost age k = 1 … max_time_lost. An unconditioned net reads X alone.

    residual = predictor(X')              X' (b, T, 8 | 10) -> (b, 8)
    x_mam    = x_cv + residual            (b, 8)
    α, σ_mam = MotionGate(x_kal, σ_kal, x_mam)
    x, σ     = fuse(fusion, ...)          (b, 8) each

One weights file holds one predictor and its gate; the three fusion modes are three ways of reading
the same network (training supervises x_mam on its own as well, see dmtrack.train.loss).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from dmtrack.motion.deform_mamba import DeformConfig, DeformMamba
from dmtrack.motion.lstm import LSTMConfig, LSTMPredictor
from dmtrack.motion.mamba import MambaConfig, MambaPredictor
from dmtrack.motion.layers import COND_DIM, STATE_DIM
from dmtrack.motion.motion_gate import FUSIONS, GateConfig, MotionGate, fuse

PREDICTORS = ("lstm", "mamba", "deform")


@dataclass(frozen=True)
class MotionNetConfig:
    """Everything that fixes the network's shapes; stored in every weights file."""

    predictor: str = "deform"
    history_length: int = 8
    d_model: int = 32  # d'
    n_layers: int = 3  # Mamba layers (LSTM: lstm_layers)
    d_state: int = 8  # n
    expand: int = 1  # e = expand · d'; 1 halves the scan's cost (bench/RESULTS_motion.md)
    d_conv: int = 4
    n_keyframes: int = 4  # K
    offset_hidden: int = 64
    lstm_layers: int = 2
    gate_hidden: int = 64
    sigma_eps: float = 5e-3  # ε of σ_mam, normalised units (= normalize.SIGMA_MIN)
    conditioned: bool = False  # entries carry [missing, log k] (module docstring); files before issue 16: False

    def __post_init__(self) -> None:
        if self.predictor not in PREDICTORS:
            raise ValueError(f"unknown predictor {self.predictor!r}; valid: {', '.join(PREDICTORS)}")
        from dmtrack.config import check_field_types

        check_field_types(self, "MotionNetConfig", minimum=1, skip=("sigma_eps",))  # sizes: integers >= 1
        check_field_types(self, "MotionNetConfig", minimum=1e-12)

    @property
    def in_dim(self) -> int:
        """Features per history entry: 8, or 10 when conditioned."""
        return COND_DIM if self.conditioned else STATE_DIM

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "MotionNetConfig":
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown MotionNetConfig fields {sorted(unknown)}")
        return cls(**d)


def build_predictor(cfg: MotionNetConfig) -> nn.Module:
    mamba = MambaConfig(cfg.d_model, cfg.n_layers, cfg.d_state, cfg.expand, cfg.d_conv)
    if cfg.predictor == "deform":
        return DeformMamba(mamba, DeformConfig(cfg.history_length, cfg.n_keyframes, cfg.offset_hidden), cfg.in_dim)
    if cfg.predictor == "mamba":
        return MambaPredictor(mamba, cfg.in_dim)
    return LSTMPredictor(LSTMConfig(cfg.d_model, cfg.lstm_layers), cfg.in_dim)


def condition(history: torch.Tensor, missing: torch.Tensor, since: torch.Tensor) -> torch.Tensor:
    """X' = [X, m, log k]: history (b, T, 8), missing (b, T) 0/1, since (b,) k >= 1 -> (b, T, 10)."""
    logk = torch.log(since.clamp(min=1.0))[:, None, None].expand(-1, history.shape[1], 1)  # (b, T, 1)
    return torch.cat([history, missing[..., None], logk], dim=-1)


class MotionNet(nn.Module):
    """Predictor + gate. forward -> (x_mam, α, σ_mam), each (b, 8) normalised.

    Inputs: history (b, T, 8), cv, kalman, kalman_sigma (b, 8), missing (b, T), since (b,)
    (the last two are read only by a conditioned net).
    """

    def __init__(self, cfg: MotionNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.predictor = build_predictor(cfg)
        self.gate = MotionGate(GateConfig(cfg.gate_hidden, cfg.sigma_eps))

    def residual(self, history, missing, since):
        """The predictor's residual (b, 8) on the constant-velocity guess."""
        x = condition(history, missing, since) if self.cfg.conditioned else history
        return self.predictor(x)

    def forward(self, history, cv, kalman, kalman_sigma, missing, since):
        x_mam = cv + self.residual(history, missing, since)  # (b, 8)
        # the gate reads x_mam but sends no gradient back into it: otherwise training trades the
        # predictor's accuracy for gate features (measured: x_mam L1 3x worse than constant velocity)
        alpha, sigma_mam = self.gate(kalman, kalman_sigma, x_mam.detach())  # (b, 8) each
        return x_mam, alpha, sigma_mam


class FusedNet(nn.Module):
    """MotionNet read in one fusion mode: (history, cv, kalman, kalman_sigma, missing, since) -> (state, sigma).

    This is the graph that runs per frame (eager, traced or exported to ONNX).
    """

    def __init__(self, net: MotionNet, fusion: str) -> None:
        super().__init__()
        if fusion not in FUSIONS:
            raise ValueError(f"unknown fusion {fusion!r}; valid: {', '.join(FUSIONS)}")
        self.net = net
        self.fusion = fusion

    def forward(self, history, cv, kalman, kalman_sigma, missing, since):
        x_mam = cv + self.net.residual(history, missing, since)  # (b, 8)
        if self.fusion == "none":
            return x_mam, kalman_sigma
        alpha, sigma_mam = self.net.gate(kalman, kalman_sigma, x_mam)
        return fuse(self.fusion, kalman, kalman_sigma, x_mam, alpha, sigma_mam)
