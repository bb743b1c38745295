"""Motion-model weights files: one predictor + gate, its config and where it came from.

A file is a torch.save'd dict (loaded with weights_only=True):
    format "dmtrack-motion", format_version, normalization_version (dmtrack.motion.normalize),
    config (MotionNetConfig fields), state_dict, meta (training command, data, losses, ...).
Loading checks all of them and every tensor's shape, and raises WeightsError naming the file and
what does not match.
"""
from __future__ import annotations

from pathlib import Path

import torch

from dmtrack.motion.net import MotionNet, MotionNetConfig
from dmtrack.motion.normalize import NORMALIZATION_VERSION

FORMAT = "dmtrack-motion"
FORMAT_VERSION = 1
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "weights"


class WeightsError(ValueError):
    """A weights file that cannot be used (missing, wrong format or version, mismatched shapes)."""


def shipped_weights(predictor: str) -> Path:
    """The weights shipped in the package for a predictor: dmtrack/weights/<predictor>.pt."""
    return SHIPPED_DIR / f"{predictor}.pt"


def save_weights(path: str | Path, net: MotionNet, meta: dict | None = None) -> None:
    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    torch.save(
        {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "normalization_version": NORMALIZATION_VERSION,
            "config": net.cfg.to_dict(),
            "state_dict": state,
            "meta": dict(meta or {}),
        },
        str(path),
    )


def load_weights(path: str | Path, predictor: str | None = None, history_length: int | None = None):
    """-> (MotionNet in eval mode, meta dict). predictor / history_length: what the caller expects."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: weights file not found")
    try:
        blob = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # not a torch file, truncated, pickled objects ...
        raise WeightsError(f"{path}: not a readable motion weights file ({exc.__class__.__name__}: {exc})") from exc
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise WeightsError(f"{path}: not a {FORMAT} weights file (no 'format': '{FORMAT}' entry)")
    if blob.get("format_version") != FORMAT_VERSION:
        raise WeightsError(
            f"{path}: format_version {blob.get('format_version')!r}, this code reads {FORMAT_VERSION}; retrain or convert"
        )
    if blob.get("normalization_version") != NORMALIZATION_VERSION:
        raise WeightsError(
            f"{path}: trained with normalization_version {blob.get('normalization_version')!r}, this code uses "
            f"{NORMALIZATION_VERSION}; retrain with `dmtrack train`"
        )
    try:
        cfg = MotionNetConfig.from_dict(dict(blob["config"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise WeightsError(f"{path}: bad config: {exc}") from exc
    if predictor is not None and cfg.predictor != predictor:
        raise WeightsError(f"{path}: holds a {cfg.predictor!r} predictor, but motion {predictor!r} was asked for")
    if history_length is not None and cfg.history_length != history_length:
        raise WeightsError(
            f"{path}: trained for history_length {cfg.history_length}, but history_length {history_length} was asked for"
        )
    net = MotionNet(cfg)
    expected = net.state_dict()
    got = blob.get("state_dict", {})
    problems = [f"missing {k} {tuple(v.shape)}" for k, v in expected.items() if k not in got]
    problems += [f"unexpected {k}" for k in got if k not in expected]
    problems += [
        f"{k}: file {tuple(got[k].shape)} vs model {tuple(v.shape)}"
        for k, v in expected.items()
        if k in got and tuple(got[k].shape) != tuple(v.shape)
    ]
    if problems:
        shown = "; ".join(problems[:5]) + (f"; ... {len(problems) - 5} more" if len(problems) > 5 else "")
        raise WeightsError(f"{path}: tensors do not match the {cfg.predictor} config: {shown}")
    net.load_state_dict(got)
    return net.eval(), dict(blob.get("meta", {}))
