"""The train / tune / test split of every sequence the project generates or loads (one place).

| split | generated sequences (``dmtrack-sim`` seed) | real sequences                        | used for                      |
| ----- | ------------------------------------------ | ------------------------------------- | ----------------------------- |
| train | 0 – 999                                    | —                                     | ``dmtrack train`` only        |
| tune  | 1000 – 1999                                | —                                     | choosing defaults, thresholds |
| test  | 2000 – 2999                                | —                                     | the tables in bench/RESULTS*  |
| eval  | —                                          | MOT15 TUD-Campus, TUD-Stadtmitte      | evaluation only, never tuned  |

A generated recording carries its seed in ``meta.json`` (``"generator": "companion.sim"``,
``"seed"``; trajectories-only folders too), so :func:`recording_split` can tell a folder's split
without trusting its name. Seeds outside 0 – 2999 belong to no split: nothing may train on them
and no table may report them. The other MOT15 sequences have no ground truth and are in no split.

The shipped motion weights are inside ``train``: ``deform.pt`` on seeds 100 – 117 (bench/make_coast_data.py),
``mamba.pt`` / ``lstm.pt`` on seeds 0 – 39 of every preset (bench/make_motion_data.sh); their prediction check (bench/RESULTS_motion.md) uses seeds 1000 – 1009 (``tune``).

This module is dependency-free so that ``dmtrack.train`` (which must not import ``companion``)
and ``companion.sim`` / ``bench/`` share it.
"""
from __future__ import annotations

import json
from pathlib import Path

__all__ = ["SPLITS", "EVAL_ONLY", "GENERATOR", "split_of", "seeds_of", "recording_seed", "recording_split"]

#: split -> inclusive seed range (first, last)
SPLITS: dict[str, tuple[int, int]] = {
    "train": (0, 999),
    "tune": (1000, 1999),
    "test": (2000, 2999),
}
#: real sequences kept for evaluation: never trained or tuned on
EVAL_ONLY: tuple[str, ...] = ("TUD-Campus", "TUD-Stadtmitte")
GENERATOR = "companion.sim"


def _ranges() -> str:
    return ", ".join(f"{k} {a}–{b}" for k, (a, b) in SPLITS.items())


def split_of(seed: int) -> str:
    """``"train"`` | ``"tune"`` | ``"test"`` for a generator seed; ValueError for a seed in no split."""
    if isinstance(seed, bool) or int(seed) != seed:
        raise ValueError(f"seed must be an integer, got {seed!r}")
    for name, (a, b) in SPLITS.items():
        if a <= seed <= b:
            return name
    raise ValueError(f"seed {seed} is in no split ({_ranges()})")


def seeds_of(split: str, n: int, offset: int = 0) -> list[int]:
    """The first ``n`` seeds of ``split`` after ``offset`` (ValueError if they do not fit)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")
    a, b = SPLITS[split]
    if n < 0 or offset < 0 or a + offset + n - 1 > b:
        raise ValueError(f"{n} seeds from offset {offset} do not fit split {split} ({a}–{b})")
    return list(range(a + offset, a + offset + n))


def recording_seed(root: str | Path) -> int | None:
    """The seed in ``root/meta.json`` of a generated recording, or None when ``root`` has no
    meta.json written by the generator. ValueError (naming the file) when meta.json is unreadable
    or a generator meta.json has no integer seed."""
    meta = Path(root) / "meta.json"
    if not meta.is_file():
        return None
    try:
        m = json.loads(meta.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{meta}: unreadable meta.json ({exc})") from exc
    if not isinstance(m, dict) or m.get("generator") != GENERATOR:
        return None
    seed = m.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"{meta}: field 'seed' must be an integer, got {seed!r}")
    return seed


def recording_split(root: str | Path) -> str | None:
    """Split of a recording folder: ``"eval"`` for the MOT15 TUD pair (by folder name), the seed's
    split for a generated recording, None when neither applies. ValueError for a generated
    recording whose seed is in no split."""
    root = Path(root)
    if any(name in part for part in root.resolve().parts for name in EVAL_ONLY):
        return "eval"
    seed = recording_seed(root)
    if seed is None:
        return None
    try:
        return split_of(seed)
    except ValueError as exc:
        raise ValueError(f"{root / 'meta.json'}: {exc}") from exc
