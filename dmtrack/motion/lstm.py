"""LSTM predictor (the ablation baseline): the same tokens and head as the Mamba predictors.

Axis glossary: b batch (tracks), t history steps (T = 8), d width d'.
    Z = LayerNorm(Linear(X))      (b, T, d)
    H = LSTM(Z)                   (b, T, d)
    x = Linear(h_T)               (b, 8)   (a residual, see normalize.py)
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from dmtrack.motion.layers import StateHead, StateTokenizer


@dataclass(frozen=True)
class LSTMConfig:
    d_model: int = 32
    n_layers: int = 2


class LSTMPredictor(nn.Module):
    """x (b, T, f) normalised history (f = 8, or 10 conditioned) -> residual (b, 8) on the
    constant-velocity guess."""

    def __init__(self, cfg: LSTMConfig, in_dim: int = 8) -> None:
        super().__init__()
        self.tokenize = StateTokenizer(cfg.d_model, in_dim)
        self.lstm = nn.LSTM(cfg.d_model, cfg.d_model, num_layers=cfg.n_layers, batch_first=True)
        self.head = StateHead(cfg.d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z, _ = self.lstm(self.tokenize(x))  # (b, T, d)
        return self.head(z[:, -1])  # (b, 8)
