"""The tracker over a long run with thousands of tracks (targets born and leaving all the time,
gaps, bursts): ids are never duplicated or reused, and the state it keeps stays bounded."""
from __future__ import annotations

import tracemalloc

import numpy as np

from dmtrack import Detections, Tracker, TrackerConfig


TABLE = np.random.default_rng(0).uniform(0, 1, (1024, 20, 4))     # (cycle, slot, start x/y, velocity x/y)


def crowd(f: int, n: int = 20, life: int = 20) -> np.ndarray:
    """n targets at a time, each crossing for `life` frames, then replaced by a new one elsewhere."""
    s = np.arange(n)
    phase = f + s * (life // n + 1)
    cycle, u = phase // life, (phase % life)
    p = TABLE[cycle % len(TABLE), s]
    x = 50 + p[:, 0] * 1100 + (p[:, 2] - 0.5) * 4 * u
    y = 50 + p[:, 1] * 550 + (p[:, 3] - 0.5) * 4 * u
    return np.column_stack([x, y, x + 30, y + 30, np.full(n, 0.9), np.zeros(n)])


def test_thousands_of_tracks_ids_never_reused_and_state_bounded():
    # no recovery stage: newcomers appear at random places, and a lost prediction's σ gate would give
    # many of them an old identity; this test needs thousands of births to count ids and state
    tr = Tracker(TrackerConfig(frame_rate=30, lost_recovery="none"))
    seen_last: dict[int, int] = {}
    sizes = []
    tracemalloc.start()
    mem = []
    for f in range(1, 2001):
        dets = crowd(f) if f % 500 else np.zeros((0, 6))       # an empty frame now and then
        out = tr.update(Detections.from_array(dets), frame_time=f / 30)
        ids = [t.track_id for t in out] + [t.track_id for t in tr.lost_tracks()]
        assert len(ids) == len(set(ids))                          # never two tracks with one id
        for i in ids:
            # an id that disappeared from both lists never comes back later (no reuse)
            assert i not in seen_last or seen_last[i] >= f - 1 - tr.config.max_time_lost - 1
            seen_last[i] = f
        sizes.append(tr.num_live)
        if f % 1000 == 0:
            mem.append(tracemalloc.get_traced_memory()[0])
    tracemalloc.stop()
    assert tr.tracks_created > 1500                               # thousands of tracks over the run
    assert max(sizes) < 20 * 4 + tr.config.max_time_lost * 2      # live + coasting, not everything ever seen
    assert mem[-1] - mem[0] < 5e6                                 # memory flat after the first 1,000 frames
    assert max(seen_last) <= tr.tracks_created                    # ids come from a counter, never wrap
