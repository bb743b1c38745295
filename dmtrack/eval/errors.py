"""Errors of the evaluation package."""
from __future__ import annotations


class EvalError(ValueError):
    """Inputs that cannot be evaluated (no ground truth found, duplicate ids in a frame, a bad
    seqinfo.ini, TrackEval missing); the message names the file or sequence at fault."""
