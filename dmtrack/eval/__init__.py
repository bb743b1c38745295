"""Evaluation of tracking results: MOTChallenge (TrackEval's HOTA / CLEAR / Identity) and the
official VisDrone-MOT protocol. Both return an `EvalResult` (per-sequence and combined scores,
rates in percent)."""
from __future__ import annotations

from pathlib import Path

from dmtrack.eval.errors import EvalError
from dmtrack.eval.mot import evaluate_mot
from dmtrack.eval.result import EvalResult
from dmtrack.eval.visdrone import evaluate_visdrone

PROTOCOLS = {"mot": evaluate_mot, "visdrone": evaluate_visdrone}


def evaluate(gt_path: str | Path, res_path: str | Path, protocol: str = "mot") -> EvalResult:
    """Evaluate with a protocol by name ("mot" or "visdrone")."""
    try:
        fn = PROTOCOLS[protocol]
    except KeyError:
        raise ValueError(f"unknown evaluation protocol {protocol!r}; valid: {', '.join(PROTOCOLS)}") from None
    return fn(gt_path, res_path)


__all__ = ["EvalError", "EvalResult", "PROTOCOLS", "evaluate", "evaluate_mot", "evaluate_visdrone"]
