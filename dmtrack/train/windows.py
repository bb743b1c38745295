"""Training windows: (T-step history, Kalman prior, lost age) -> true state, from ground-truth tracks.

Inputs must look like what the tracker feeds the motion model, so every ground-truth track is
replayed as the tracker would see it (one batched pass over all tracks, frame by frame):

1. detector-like observations. A track given as (L, 8) [gt box, observed box] carries its own:
   the recording's det.txt boxes matched to the ground truth (dmtrack.train.data; the generator's
   "clean" and "visdrone" detector models, companion/sim/detector.py, with their jitter, misses
   and long gaps), NaN where the detector missed it. A (L, 4) track gets synthetic ones: the true
   box with Gaussian jitter — centre σ_p·h, width and height multiplied by (1 + N(0, σ_s)) — σ_p,
   σ_s drawn per track from the AugmentConfig ranges, single-frame misses (miss_prob) and gaps of
   1..max_gap frames starting with probability gap_prob per frame;
2. the first frame is always observed (birth);
3. the tracker's Kalman filter (dmtrack.kalman.KalmanFilter, ByteTrack noise): initiate at birth,
   then predict every frame (a lost track's height velocity zeroed first, as the tracker does) and
   update on observed frames. The prior (mean, sqrt(diag P)) of the frame being predicted is the
   gate input: k predict steps for a track last observed k frames ago;
4. the history (dmtrack.motion.history rule): the observed box, or the Kalman predicted box on a
   missed frame, with velocities as differences of consecutive entries, young tracks padded; the
   lost age k (frames since the last observation) and the missing mask (history.missing_mask).

Only frames where the object is observed give a window (that is where the tracker gates and
scores a detection against the prediction), at every lost age k = 1 … max_since.

Approximation (documented): in the tracker the Kalman prior mean is replaced by the learned state
and missed frames store the learned prediction; here both come from the Kalman filter alone, so
windows can be built once before training.

Targets: the true box [cx, cy, a, h] and its true per-frame velocity (gt_t - gt_{t-1}) (the L1
term); the observed box with the true velocity (`target_obs`, the NLL term: σ is trained against
the detection it gates).
Arrays are normalised with dmtrack.motion.normalize, exactly as inference does; windows whose
normalised target exceeds MAX_TARGET are dropped (truncated boxes at the border, see below).

Flags per window (for the prediction-quality bench), from the ground truth around the target:
    TURN   heading change between v_t and mean(v_{t-3..t-1}) > 8°, both speeds > 1 px/frame
    SPEED  | |v_t| - |v_prev| | > max(0.3 px, 15 % of |v_prev|)        (braking, accelerating)
    GAP    a missed detection in the window or at the target frame (coasting / after occlusion)
"""
from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np

from dmtrack.motion import history as H
from dmtrack.motion.normalize import normalize, normalize_target

TURN, SPEED, GAP = 1, 2, 4
MAX_TARGET = 5.0  # windows whose normalised target exceeds this (|Δ| > 5 box heights or 5x aspect in one
# frame: boxes truncated at the image border, targets leaving the view) are dropped as outliers


@dataclass(frozen=True)
class AugmentConfig:
    """Detector-like jitter and gaps (see the module docstring)."""

    pos_noise: tuple[float, float] = (0.005, 0.04)  # σ_p range, fraction of the box height
    size_noise: tuple[float, float] = (0.005, 0.04)  # σ_s range, relative
    miss_prob: float = 0.03
    gap_prob: float = 0.01
    max_gap: int = 12
    copies: int = 1  # augmented replays of every track (synthetic observations only)
    max_since: int = 60  # windows at lost ages k > max_since are dropped (the tracker deletes such tracks)

    def __post_init__(self) -> None:
        from dmtrack.config import check_field_types

        check_field_types(self, "AugmentConfig", minimum=0)
        for name in ("pos_noise", "size_noise"):
            lo, hi = getattr(self, name)
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in (lo, hi)) \
                    or not 0 <= lo <= hi:
                raise ValueError(f"AugmentConfig.{name} must be (lo, hi) with 0 <= lo <= hi, got {(lo, hi)}")
        if not (0 <= self.miss_prob < 1 and 0 <= self.gap_prob < 1 and self.max_gap >= 1 and self.copies >= 1):
            raise ValueError(f"AugmentConfig out of range: {self}")


@dataclass
class WindowSet:
    """M windows. history (M, T, 8), cv, kalman, kalman_sigma, target, target_obs (M, 8) float32
    normalised; missing (M, T), since (M,) float32; offset, scale (M, 8) float64 (back to pixels);
    target_abs (M, 8), kalman_abs (M, 8) float64; flags (M,) int (TURN | SPEED | GAP); track (M,)
    int index of the source track."""

    history: np.ndarray
    cv: np.ndarray
    kalman: np.ndarray
    kalman_sigma: np.ndarray
    missing: np.ndarray
    since: np.ndarray
    target: np.ndarray
    target_obs: np.ndarray
    offset: np.ndarray
    scale: np.ndarray
    target_abs: np.ndarray
    kalman_abs: np.ndarray
    flags: np.ndarray
    track: np.ndarray

    def __len__(self) -> int:
        return len(self.target)

    def subset(self, idx: np.ndarray) -> "WindowSet":
        return WindowSet(**{k: v[idx] for k, v in self.__dict__.items()})

    @staticmethod
    def concat(parts: list["WindowSet"]) -> "WindowSet":
        return WindowSet(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in parts[0].__dict__})


def _kalman():
    from dmtrack.kalman import KalmanFilter, sigma_of

    return KalmanFilter(), sigma_of


def _observe(gt: np.ndarray, L: np.ndarray, aug: AugmentConfig, rng: np.random.Generator):
    """gt (n, Lmax, 4) states -> (obs (n, Lmax, 4), observed (n, Lmax) bool)."""
    n, Lmax, _ = gt.shape
    sp = rng.uniform(*aug.pos_noise, size=(n, 1))
    ss = rng.uniform(*aug.size_noise, size=(n, 1))
    h = gt[..., 3]
    w = gt[..., 2] * h
    cx = gt[..., 0] + rng.standard_normal((n, Lmax)) * sp * h
    cy = gt[..., 1] + rng.standard_normal((n, Lmax)) * sp * h
    wn = w * np.clip(1 + rng.standard_normal((n, Lmax)) * ss, 0.5, 1.5)
    hn = h * np.clip(1 + rng.standard_normal((n, Lmax)) * ss, 0.5, 1.5)
    obs = np.stack([cx, cy, wn / np.maximum(hn, 1e-6), hn], axis=-1)
    observed = rng.random((n, Lmax)) >= aug.miss_prob
    starts = rng.random((n, Lmax)) < aug.gap_prob
    for i, t in zip(*np.nonzero(starts)):
        observed[i, t : t + rng.integers(1, aug.max_gap + 1)] = False
    observed[:, 0] = True
    return obs, observed


def _flags(gt: np.ndarray, t: int) -> np.ndarray:
    """TURN | SPEED flags for targets at frame t, gt (n, Lmax, 4)."""
    n = len(gt)
    if t < 4:
        return np.zeros(n, dtype=np.int64)
    v = gt[:, t, :2] - gt[:, t - 1, :2]  # (n, 2)
    vp = (gt[:, t - 1, :2] - gt[:, t - 4, :2]) / 3
    s, sp = np.linalg.norm(v, axis=1), np.linalg.norm(vp, axis=1)
    cos = (v * vp).sum(1) / np.maximum(s * sp, 1e-9)
    turn = (s > 1) & (sp > 1) & (cos < np.cos(np.radians(8)))
    speed = np.abs(s - sp) > np.maximum(0.3, 0.15 * sp)
    return turn * TURN + speed * SPEED


def build_windows(
    tracks: list[np.ndarray], T: int = 8, aug: AugmentConfig = AugmentConfig(), seed: int = 0, chunk: int = 1024
) -> WindowSet:
    """tracks: ground-truth box states (L_i, 4) [cx, cy, a, h] on consecutive frames, L_i >= 2, or
    (L_i, 8) [gt box, observed box (NaN: missed)] (module docstring). One kind per call."""
    rng = np.random.default_rng(seed)
    kf, sigma_of = _kalman()
    if len({tr.shape[1] for tr in tracks}) > 1:
        raise ValueError("build_windows: tracks mix (L, 4) and (L, 8) arrays")
    items = [(i, tr) for i, tr in enumerate(tracks) if len(tr) >= 2
             for _ in range(aug.copies if tr.shape[1] == 4 else 1)]
    items.sort(key=lambda it: len(it[1]))
    parts = []
    for c0 in range(0, len(items), chunk):
        group = items[c0 : c0 + chunk]
        parts.append(_replay([g[1] for g in group], np.array([g[0] for g in group]), T, aug, rng, kf, sigma_of))
    if not parts:
        raise ValueError("no track with at least 2 frames to build windows from")
    return WindowSet.concat(parts)


def _replay(tracks, track_ids, T, aug, rng, kf, sigma_of) -> WindowSet:
    n = len(tracks)
    L = np.array([len(t) for t in tracks])
    Lmax = L.max()
    full = np.stack([np.concatenate([t, np.repeat(t[-1:], Lmax - len(t), 0)]) for t in tracks])  # (n, Lmax, 4 | 8)
    gt = full[..., :4]
    if full.shape[2] == 8:  # observations from the recording's detections
        obs = full[..., 4:].copy()
        observed = np.isfinite(obs).all(-1)
        observed[:, 0] = True
        obs[:, 0] = np.where(np.isfinite(obs[:, 0]), obs[:, 0], gt[:, 0])
    else:
        obs, observed = _observe(gt, L, aug, rng)
    mean, cov = kf.initiate(obs[:, 0])
    entries = H.new_entry(obs[:, 0], None)
    hist, lengths = H.init_histories(entries, T), np.ones(n, dtype=np.int64)
    missed_recent = np.zeros((n, T), dtype=bool)  # missed flags aligned with the history slots
    since = np.ones(n, dtype=np.int64)  # frames since the last observation, for the frame predicted
    out = {k: [] for k in ("history", "kal", "sig", "target", "target_obs", "since", "flags", "track")}
    for t in range(1, Lmax):
        seen = observed[:, t]
        use = (t < L) & seen & (since <= aug.max_since)
        lost = since > 1
        mean = mean.copy()
        mean[lost, 7] = 0.0  # the tracker: a lost track's height stops changing (ByteTrack)
        prior_mean, prior_cov = kf.predict(mean, cov)  # the prior of frame t
        target = np.concatenate([gt[:, t], gt[:, t] - gt[:, t - 1]], axis=1)  # (n, 8)
        flags = _flags(gt, t) + GAP * (missed_recent.any(1) | ~observed[:, t])
        out["history"].append(hist[use])
        out["kal"].append(prior_mean[use])
        out["sig"].append(sigma_of(prior_cov)[use])
        out["target"].append(target[use])
        out["target_obs"].append(np.concatenate([obs[use, t], target[use, 4:]], axis=1))
        out["since"].append(since[use])
        out["flags"].append(flags[use])
        out["track"].append(track_ids[use])
        # the tracker's step: update observed tracks, coast the others on the prediction
        mean, cov = prior_mean.copy(), prior_cov.copy()
        if seen.any():
            mean[seen], cov[seen] = kf.update(prior_mean[seen], prior_cov[seen], obs[seen, t])
        box = np.where(seen[:, None], obs[:, t], prior_mean[:, :4])
        hist, lengths = H.push(hist, lengths, H.new_entry(box, hist[:, -1]))
        missed_recent = np.concatenate([missed_recent[:, 1:], ~seen[:, None]], axis=1)
        since = np.where(seen, 1, since + 1)
    hist_abs = np.concatenate(out["history"])
    kal_abs = np.concatenate(out["kal"])
    nz = normalize(hist_abs, kal_abs, np.concatenate(out["sig"]))
    target_abs = np.concatenate(out["target"])
    target_n = normalize_target(target_abs, nz.offset, nz.scale)
    target_obs = normalize_target(np.concatenate(out["target_obs"]), nz.offset, nz.scale)
    since_all = np.concatenate(out["since"])
    keep = (np.abs(target_n).max(1) <= MAX_TARGET) & (np.abs(target_obs).max(1) <= MAX_TARGET)
    return WindowSet(
        history=nz.history, cv=nz.cv, kalman=nz.kalman, kalman_sigma=nz.kalman_sigma,
        missing=H.missing_mask(since_all, T), since=since_all.astype(np.float32),
        target=target_n, target_obs=target_obs, offset=nz.offset, scale=nz.scale, target_abs=target_abs,
        kalman_abs=kal_abs, flags=np.concatenate(out["flags"]), track=np.concatenate(out["track"]),
    ).subset(keep)
