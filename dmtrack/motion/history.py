"""Track histories: the T most recent motion states of every track, kept in one array.

An entry is [cx, cy, a, h, vx, vy, va, vh]: the box of the matched detection (or the predicted box
when the track was not matched) and its per-frame difference with the previous entry (zero for the
first entry). Tracks younger than T frames are front-padded by repeating their oldest entry with
zero velocity. Training windows (dmtrack.train) are built with `window_from_boxes`, the same rule.

A track last matched k frames ago (k = frames since observation, 1 for a track matched in the
previous frame) has coasted k - 1 frames, so its k - 1 newest entries are predicted boxes:
`missing_mask` flags them. Earlier gaps are not flagged (the tracker keeps no per-entry record;
training windows follow the same rule, dmtrack.train.windows).
"""
from __future__ import annotations

import numpy as np

STATE_DIM = 8


def new_entry(box_state: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """box_state (N, 4) [cx, cy, a, h]; previous (N, 8) or None -> entries (N, 8)."""
    box_state = np.asarray(box_state, dtype=np.float64)
    vel = np.zeros_like(box_state) if previous is None else box_state - previous[:, :4]
    return np.concatenate([box_state, vel], axis=1)


def init_histories(first: np.ndarray, T: int) -> np.ndarray:
    """first (N, 8) entries -> (N, T, 8) histories filled with the padded first entry."""
    pad = first.copy()
    pad[:, 4:] = 0.0
    return np.repeat(pad[:, None, :], T, axis=1)


def push(histories: np.ndarray, lengths: np.ndarray, entries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shift every history left by one and append entries (N, 8); returns new (histories, lengths)."""
    T = histories.shape[1]
    out = np.empty_like(histories)
    out[:, :-1] = histories[:, 1:]
    out[:, -1] = entries
    return out, np.minimum(lengths + 1, T)


def window_from_boxes(box_states: np.ndarray, T: int) -> tuple[np.ndarray, int]:
    """Build one history from a track's consecutive box states (L, 4), L >= 1, oldest first.

    Returns (history (T, 8), length = min(L, T)) exactly as the tracker holds it after L frames:
    velocities are differences with the previous box, zero for the track's very first box.
    """
    box_states = np.asarray(box_states, dtype=np.float64)
    vel = np.zeros_like(box_states)
    vel[1:] = box_states[1:] - box_states[:-1]
    entries = np.concatenate([box_states, vel], axis=1)[-T:]  # (min(L, T), 8)
    n = len(entries)
    hist = init_histories(entries[:1], T)[0]  # (T, 8) padding = oldest kept entry, zero velocity
    hist[T - n:] = entries
    return hist, n


def missing_mask(since: np.ndarray, T: int) -> np.ndarray:
    """since (N,) frames since the last observation (>= 1) -> (N, T) float32, 1 on the newest
    min(k - 1, T) entries (the coasted ones), 0 elsewhere."""
    since = np.asarray(since, dtype=np.int64)
    coasted = np.clip(since - 1, 0, T)[:, None]  # (N, 1)
    return (np.arange(T)[None, :] >= T - coasted).astype(np.float32)
