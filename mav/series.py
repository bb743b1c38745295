"""Time series of telemetry samples and the one rule for reading a series at a time.

:class:`TimeSeries` holds the samples of one kind (attitude, local or global position, gimbal
attitude) in time order; :func:`bracket` is the only place that decides which samples answer a
query time t, and so the only hold / gap rule of the telemetry store (mav.telemetry).

The bracket / hold / gap rule
-----------------------------
Samples t_0 < t_1 < … < t_{n−1}, each with a generation g_k (a clock step or reboot, or a
position jump, starts a new one)::

    inside   t_0 ≤ t < t_{n−1}:  i0 = the last sample at or before t, i1 = i0 + 1
             answered when t_{i1} − t_{i0} ≤ max_gap                           (else 'gap')
                          and g_{i0} = g_{i1}                                  (else 'clock_jump')
             value = (1 − a)·v_{i0} + a·v_{i1},  a = (t − t_{i0}) / (t_{i1} − t_{i0}) ∈ [0, 1)
             (slerp for quaternions)
    outside  t < t_0 or t ≥ t_{n−1}:  the nearest end sample e held, when |t − t_e| ≤ hold
             (else 'before' / 'after'); the same on both sides — except before t_0 once the ring
             has dropped older samples (``first_index`` > 0): there were samples around t, they
             are gone, so 'before'
             extrapolate=True, after the newest sample only: instead of holding, the newest two
             samples continued at their rate (a > 1) when they themselves satisfy the inside rule;
             held otherwise

The parameters are the only differences between the series: ``max_gap`` (attitude
``stale_after_s``, position ``position_max_gap_s``, gimbal ``gimbal_max_gap_s``), ``hold``
(attitude and position ``max_extrapolate_s``, gimbal ``gimbal_max_gap_s``) and ``extrapolate``
(the attitude alone: it carries body rates, a constant rate over 0.25 s is a better guess than a
constant angle; a held position is the safer guess for a geolocation).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TimeSeries", "Bracket", "bracket"]


class TimeSeries:
    """Bounded, time-sorted samples: times (n,), values (n, width), generation (n,).

    Stored in arrays of 2·capacity; when the end is reached the newest ``capacity`` rows move to
    the front (amortised O(1) append, contiguous views for ``np.searchsorted``).

    Every sample also has an absolute index (0 for the first ever appended): ``first_index`` is
    that of ``times[0]``, ``end_index`` one past the newest. A clock step that removes samples
    (see :meth:`append`) counts in ``cuts`` and leaves the first removed index in ``cut_index``,
    so that caches keyed by absolute index (:class:`mav.smoothing.SeriesSmoother`) can drop what it touched.
    """

    def __init__(self, width: int, capacity: int) -> None:
        self.capacity = int(capacity)
        self._t = np.empty(2 * self.capacity)
        self._v = np.empty((2 * self.capacity, width))
        self._g = np.empty(2 * self.capacity, dtype=np.int64)
        self._s = 0
        self._e = 0
        self._abs0 = 0          # absolute index of storage row 0
        self.cuts = 0
        self.cut_index = 0

    @property
    def first_index(self) -> int:
        return self._abs0 + self._s

    @property
    def end_index(self) -> int:
        return self._abs0 + self._e

    def __len__(self) -> int:
        return self._e - self._s

    @property
    def times(self) -> np.ndarray:
        return self._t[self._s:self._e]

    @property
    def values(self) -> np.ndarray:
        return self._v[self._s:self._e]

    @property
    def generations(self) -> np.ndarray:
        return self._g[self._s:self._e]

    def last_time(self) -> float | None:
        return float(self._t[self._e - 1]) if self._e > self._s else None

    def append(self, t: float, v, generation: int) -> str:
        """Add a sample. Returns 'ok', 'out_of_order' or 'duplicate' (the last two are not added).

        A sample of a newer generation that is earlier than stored samples (the time base stepped
        back) first removes the stored samples at or after it.
        """
        if self._e > self._s:
            last = self._t[self._e - 1]
            if t <= last:
                if generation != self._g[self._e - 1]:
                    cut = self._s + int(np.searchsorted(self.times, t, side="left"))
                    self._e = cut
                    self.cuts += 1
                    self.cut_index = self._abs0 + cut
                elif t == last:
                    return "duplicate"
                else:
                    return "out_of_order"
        if self._e == len(self._t):
            keep = min(self.capacity - 1, self._e - self._s)
            self._t[:keep] = self._t[self._e - keep:self._e]
            self._v[:keep] = self._v[self._e - keep:self._e]
            self._g[:keep] = self._g[self._e - keep:self._e]
            self._abs0 += self._e - keep
            self._s, self._e = 0, keep
        self._t[self._e] = t
        self._v[self._e] = v
        self._g[self._e] = generation
        self._e += 1
        if self._e - self._s > self.capacity:
            self._s += 1
        return "ok"

    def index_after(self, t: float) -> int:
        """Index i (into ``times``) of the first sample later than t (0..n)."""
        return int(np.searchsorted(self.times, t, side="right"))


@dataclass(frozen=True)
class Bracket:
    """Which samples answer a query time (:func:`bracket`).

    reason  'ok' | 'empty' | 'before' | 'after' | 'gap' | 'clock_jump'
    i0, i1  indices into the series' ``times`` (i0 == i1: one sample, held); −1 when not 'ok'
    a       weight of i1: value = (1 − a)·v[i0] + a·v[i1]; in [0, 1), > 1 when extrapolated
    how     '' (interpolated) | 'held' | 'extrapolated'
    detail  why not, in words with the times
    """

    reason: str
    i0: int = -1
    i1: int = -1
    a: float = 0.0
    how: str = ""
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.reason == "ok"

    @property
    def rows(self) -> tuple[int, ...]:
        """The sample indices used: one (held) or two."""
        return (self.i0,) if self.i0 == self.i1 else (self.i0, self.i1)


def bracket(series: TimeSeries, t: float, max_gap: float, hold: float, extrapolate: bool = False,
            what: str = "sample") -> Bracket:
    """The samples of ``series`` that answer time t, by the rule of the module docstring.

    max_gap: largest spacing of two samples interpolated across (s); hold: how far before the
    first or after the newest sample an end sample still answers (s); extrapolate: after the
    newest sample continue the newest two instead of holding; what: the series' name in details.
    """
    n = len(series)
    if n == 0:
        return Bracket("empty", detail=f"no {what} yet")
    times = series.times
    i = series.index_after(t)
    if i == 0:
        if times[0] - t > hold or series.first_index > 0:
            return Bracket("before", detail=f"t = {t:.3f}, first {what} at {times[0]:.3f}"
                           + (" (older samples dropped from the ring)" if series.first_index > 0 else ""))
        return Bracket("ok", 0, 0, 0.0, "held")
    if i == n:
        dt = t - times[-1]
        if dt > hold:
            return Bracket("after", detail=f"t = {t:.3f} is {dt:.3f} s after the newest {what} ({times[-1]:.3f})")
        gens = series.generations
        if (not extrapolate or dt == 0 or n < 2 or gens[-2] != gens[-1] or times[-1] - times[-2] > max_gap):
            return Bracket("ok", n - 1, n - 1, 0.0, "held")
        return Bracket("ok", n - 2, n - 1, float((t - times[-2]) / (times[-1] - times[-2])), "extrapolated")
    t0, t1 = times[i - 1], times[i]
    if series.generations[i - 1] != series.generations[i]:
        return Bracket("clock_jump", detail=f"t = {t:.3f} lies between {t0:.3f} and {t1:.3f} across a reboot/clock step")
    if t1 - t0 > max_gap:
        return Bracket("gap", detail=f"t = {t:.3f}: {what} samples {t0:.3f} and {t1:.3f} are {t1 - t0:.3f} s apart")
    return Bracket("ok", i - 1, i, float((t - t0) / (t1 - t0)))
