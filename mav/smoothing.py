"""Smoothed rows of a telemetry series: the block / tail cache over :mod:`dmtrack.geometry.smoothing`.

The maths (local polynomial fits, the bandwidth chosen by leave-one-out, the rate-aided attitude)
is dmtrack.geometry.smoothing's; this module decides which rows are smoothed together and when a
smoothed value is final, for a :class:`mav.series.TimeSeries` that grows sample by sample (live or
replayed). The telemetry store (mav.telemetry) reads its series through :meth:`SeriesSmoother.row`
instead of the raw values when ``TelemetryConfig.smooth_*`` is on.
"""
from __future__ import annotations

import numpy as np

from mav.series import TimeSeries

__all__ = ["SeriesSmoother"]


class SeriesSmoother:
    """Smoothed rows of a :class:`TimeSeries` (:mod:`dmtrack.geometry.smoothing`), per block of
    ``block`` rows (absolute indices b·block … (b+1)·block − 1).

    A block's choice is scored over the block and half a block on each side (2·block rows: the
    choices of neighbouring blocks overlap, and a few noisy residuals do not decide one; this
    halved the homography error of the 32-row blocks scored alone on the bench suite). A block is
    *final* once ``max_halfwidth`` newer samples exist after those rows: its window choice and
    values are computed once (every candidate scored) and cached; they change again only if a clock
    step removes samples (``TimeSeries.cuts``). The rows after the last final block — the *tail*,
    at most 1.5·block + max_halfwidth newest samples — are smoothed with what has arrived
    (one-sided windows at the newest sample: no latency is added) and recomputed once per new
    sample when queried. The tail takes, per component, the window chosen for the last final
    block or the raw samples, whichever its newest ``block`` samples score better: a change of
    regime moves the newest samples towards less smoothing at once, towards more only when a block
    completes. This keeps the live cost to one small fit per new sample (≈ 0.3-0.7 ms); before any
    block is final all candidates are scored on the tail.

    kind ``'attitude'``: columns q (0:4), ω (4:7), P (7:11) of TelemetryStore.attitude → q̂ (4,);
    ``'quaternion'``: q (0:4) without rates (the gimbal's) → q̂ (4,); ``'vector'``: every column.
    Windows never span a generation change nor two samples more than ``max_gap`` apart (those are
    not interpolated across either).
    """

    def __init__(self, series: TimeSeries, kind: str, max_gap: float, block: int, max_halfwidth: int) -> None:
        from dmtrack.geometry.smoothing import candidates

        if kind not in ("attitude", "quaternion", "vector"):
            raise ValueError(f"SeriesSmoother kind: {kind!r} is not one of attitude, quaternion, vector")
        self.series = series
        self.kind = kind
        self.max_gap = float(max_gap)
        self.block = int(block)
        self.cands = candidates(max_halfwidth)
        self.M = max(m for _, m in self.cands)
        self.ext = self.block // 2             # scored rows beyond each side of a block
        self._final: dict[int, tuple] = {}   # block -> (values (block, d), choice (d,) indices into cands)
        self._tail: tuple | None = None      # (end_index, choice (d,), first abs row computed, values (n, d))
        self._cuts = series.cuts
        self.blocks_computed = 0             # final blocks (every candidate) and tails computed, for tests
        self.tails_computed = 0

    def _last_final_block(self) -> int:
        """b of the newest final block ((b+1)·block + ext + M ≤ end_index); −1 when none."""
        return (self.series.end_index - self.M - self.ext) // self.block - 1

    def row(self, i: int) -> np.ndarray:
        """Smoothed value of ``series`` row i (index into ``series.times``)."""
        s = self.series
        if s.cuts != self._cuts:
            self._check_cuts()
        a = s.first_index + int(i)
        b = a // self.block
        end = s.end_index
        if (b + 1) * self.block + self.ext + self.M <= end:     # a final block
            hit = self._final.get(b)
            return (hit if hit is not None else self._final_block(b))[0][a - b * self.block]
        if self._tail is None or self._tail[0] != end:
            self._tail = (end, *self._compute_tail())
        if a < self._tail[2]:
            self._extend_tail()
        return self._tail[3][a - self._tail[2]]

    def final_time(self) -> float | None:
        """Newest sample time whose smoothed value is final (None when none is yet)."""
        s = self.series
        last = (self._last_final_block() + 1) * self.block - 1   # last row of the last final block
        return float(s.times[last - s.first_index]) if last >= s.first_index else None

    def _check_cuts(self) -> None:
        s = self.series
        if s.cuts == self._cuts:
            return
        if s.cuts == self._cuts + 1:   # samples from cut_index on were removed: drop what they were part of
            for k in [k for k in self._final if (k + 1) * self.block + self.ext + self.M > s.cut_index]:
                del self._final[k]
        else:
            self._final.clear()
        self._tail = None
        self._cuts = s.cuts

    def _final_block(self, b: int) -> tuple:
        hit = self._final.get(b)
        if hit is None:
            B, x = self.block, self.ext
            vals, ch = self._compute(b * B - x, (b + 1) * B + x, self.cands, None)
            hit = self._final[b] = (vals[x:x + B], ch)
            self.blocks_computed += 1
            s = self.series
            if len(self._final) > s.capacity // self.block + 8:   # evict blocks the ring has dropped
                for k in [k for k in self._final if (k + 1) * self.block <= s.first_index]:
                    del self._final[k]
        return hit

    def _compute_tail(self) -> tuple:
        """(choice (d,), first abs row computed, values) of the tail: the choice is scored on its newest
        ``block`` rows (where live queries fall), which are computed; older tail rows only on demand
        (:meth:`_extend_tail`, the same choice: an answer never depends on what was asked before)."""
        bf = self._last_final_block()
        r0 = max((bf + 1) * self.block, self.series.end_index - self.block, self.series.first_index)
        cands, allowed = self.cands, None
        prev = self._final.get(bf) if bf >= 0 else None
        if prev is None and bf >= 0 and bf * self.block >= self.series.first_index:
            prev = self._final_block(bf)
        if prev is not None:   # RAW or the last final block's window, per component
            ch = prev[1]
            cands = sorted({self.cands[0]} | {self.cands[c] for c in ch}, key=self.cands.index)
            allowed = np.array([[k == self.cands[0] or k == self.cands[c] for c in ch] for k in cands])
        vals, ch = self._compute(r0, self.series.end_index, cands, allowed)
        self.tails_computed += 1
        return ch, r0, vals

    def _extend_tail(self) -> None:
        """Compute the tail's older rows (from the last final block on) with the tail's choice."""
        end, ch, lo, vals = self._tail
        r0 = max((self._last_final_block() + 1) * self.block, self.series.first_index)
        cands = sorted({self.cands[c] for c in ch}, key=self.cands.index)
        allowed = np.array([[k == self.cands[c] for c in ch] for k in cands])
        older, _ = self._compute(r0, lo, cands, allowed)
        self._tail = (end, ch, r0, np.concatenate([older, vals]))

    def _compute(self, a0: int, a1: int, cands, allowed) -> tuple:
        """(values (a1 − a0, d) NaN for rows the ring has dropped, choice (d,) into ``cands``) of
        absolute rows a0 … a1 − 1, scored together."""
        from dmtrack.geometry.smoothing import smooth_attitude_rows, smooth_vector_rows

        s = self.series
        M = max(1, max(m for _, m in cands))                          # RAW alone: m = 0
        first, end = s.first_index, s.end_index
        r0, r1 = max(a0, first), min(a1, end)                       # the rows (absolute)
        lo, hi = max(a0 - M, first), min(a1 + M, end)               # with their windows' context
        t = s.times[lo - first:hi - first]
        g = s.generations[lo - first:hi - first]
        v = s.values[lo - first:hi - first]
        brk = (np.diff(t) > self.max_gap) | (np.diff(g) != 0)
        segment = np.concatenate([[0], np.cumsum(brk)])             # (n,) window boundaries
        rows = np.arange(r0 - lo, r1 - lo)
        if self.kind == "attitude":
            est, ch = smooth_attitude_rows(t, segment, v[:, 0:4], v[:, 7:11], rows, cands, allowed)
        elif self.kind == "quaternion":
            P = np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), (len(t), 4))   # no rates: P constant
            est, ch = smooth_attitude_rows(t, segment, v[:, 0:4], P, rows, cands, allowed)
        else:
            est, ch = smooth_vector_rows(t, segment, v, rows, cands, allowed)
        out = np.full((a1 - a0, est.shape[1]), np.nan)
        out[r0 - a0:r1 - a0] = est
        if cands is not self.cands:   # choice as indices into self.cands
            ch = np.array([self.cands.index(cands[c]) for c in ch])
        return out, ch
