"""Local polynomial smoothing of telemetry samples, the bandwidth chosen from the data (leave-one-out).

Why: the autopilot's attitude and position samples carry white per-sample noise. Telemetry CMC
turns the difference of two poses 1/30 s apart into a homography, so on smooth flight that noise
is most of what the warp adds (the Kalman velocity already follows a smooth camera motion). A
fixed smoothing window is no answer: on a vibrating airframe the sample-to-sample motion is real
camera motion. So the window is chosen from the data, per block of samples and per component, by
leave-one-out cross-validation: a vibration-rich block keeps a small window, a smooth noisy block
gets a wide one. The attitude is smoothed *after* removing what the gyro explains (rate-aided,
below), so the vibration is kept by the gyro and the angle noise still averages out.

Glossary (shapes): B rows of a block (smoothed and scored together), M largest half-width,
W = 2M+1 window slots around a row (slot M is the row itself), K candidates (p, m), d components.

Local polynomial fit at row k, candidate (degree p, half-width m samples)::

    rows j = k−m … k+m of the row's segment (one-sided near a segment's ends or the newest sample)
    τ_j = (t_j − t_k) / h_k,     h_k = (m+1)/m · max_j |t_j − t_k|     (h = (m+1)Δ when regular)
    w_j = (1 − |τ_j|³)³                                                (tricube)
    β̂ = argmin_β Σ_j w_j (y_j − Σ_{r≤p} β_r τ_j^r)²,   ŷ_k = β̂_0 = Σ_j ℓ_kj y_j
    ℓ_k = e_0ᵀ A⁻¹ Xᵀ W,   A_rs = S_{r+s},   S_r = Σ_j w_j τ_j^r
    ℓ_kk = (A⁻¹)_00                                                    (the row itself: τ = 0, w = 1)

Leave-one-out residual of a linear smoother (no refit)::

    r_k = (y_k − ŷ_k) / (1 − ℓ_kk)

Choice per block and component c: the candidate with the least expected squared error against a
fresh sample at the block's rows (ties: the earlier, i.e. less smoothing)::

    smoother (p, m):      CV = Σ_k r_k,c²        E r_k² = σ² + E(f̂_{−k} − f_k)²
    RAW (the samples):    2 n σ̂_c²               E(y'_k − y_k)² = 2σ²  (ŷ_k = y_k, ℓ_kk = 1)

so the minimum balances the noise that small windows keep against the motion that large ones
flatten, and keeps the samples when smoothing cannot beat them. The sums run over the rows where
every candidate has its p + 2 rows (one degree of freedom left for r_k): all but the first and
last sample of a segment. Where the chosen candidate has too few rows, the sample is kept.
σ̂² is :func:`noise_variance`'s difference-based estimate from the block and its windows' context.

Why RAW is scored apart: leave-one-out cannot score it (ℓ_kk = 1), and the smallest smoother's
leave-one-out prediction — the interpolation of the neighbours — takes a manoeuvre between sparse
samples for noise. Without RAW the real SITL log (4 Hz ATTITUDE, EKF output) had samples moved
by up to 6° inside a 150°/s roll; with it at most 0.1°.

Values are centred on each row, y_kj = y_j − y_k (so y_kk = 0 and r_k = −ŷ_k / (1 − ℓ_kk)).

Attitude, rate-aided (the gyro carries the fast motion, the angles the slow one)::

    P_{j+1} = P_j ⊗ exp(½(ω_j + ω_{j+1}) (t_{j+1} − t_j))   (ω body rates rad/s; P: integrated gyro)
    q̃_j = q_c ⊗ P_c⁻¹ ⊗ P_j                                  (the gyro's attitude, anchored at a row c)
    e_j = log(q̃_j⁻¹ ⊗ q_j)                                  (3, body axes: what the gyro misses)
    q̂_k = q̃_k ⊗ exp(ê_k)                                    ê: the smoother above on e

e holds the angle noise and the gyro's noise, drift and integration error: white or slow, so the
choice is a wide window there while the vibration, in P, is kept. Without rates (NaN) P stays
constant, e_j = log(q_c⁻¹ q_j) and this is plain smoothing of the angles (the gimbal's); rates
that do not match the angles make e rough and the choice falls to small windows or RAW.

Measured (bench/out suite, 1280×720, noise-free recording as truth): the frame-to-frame
telemetry homography error fell from 2.0 px RMS (raw samples) to 1.0 px (this), 1.7 px without
the rates; on noise-free telemetry it moved the homography by ≤ 0.1 px.
"""
from __future__ import annotations

import numpy as np

from dmtrack.geometry.rotations import quat_conj, quat_exp, quat_log

__all__ = [
    "HALFWIDTHS",
    "DEGREES",
    "RAW",
    "candidates",
    "window_rows",
    "fit_candidates",
    "noise_variance",
    "choose",
    "smooth_rows",
    "gyro_increment",
    "smooth_vector_rows",
    "smooth_attitude_rows",
]

#: half-widths m tried (samples each side), a factor-2 grid (the risk is flat near its minimum);
#: those ≤ the configured largest are used
HALFWIDTHS = (1, 2, 4, 8, 16, 32, 64, 128)
#: local polynomial degrees tried: 1 (local linear, flattens peaks less than a mean), 2 (keeps curvature)
DEGREES = (1, 2)


#: the candidate that stands for the samples themselves (no smoothing; module docstring)
RAW = (0, 0)


def candidates(max_halfwidth: int) -> list[tuple[int, int]]:
    """(p, m) pairs: RAW first, then every degree with every half-width ≤ max_halfwidth of HALFWIDTHS
    that leaves one degree of freedom (2m + 1 ≥ p + 2)."""
    return [RAW] + [(p, m) for m in HALFWIDTHS if m <= max_halfwidth for p in DEGREES if 2 * m + 1 >= p + 2]


def window_rows(times: np.ndarray, segment: np.ndarray, rows: np.ndarray, M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Window of every row: idx (B, W) indices into times (clipped), dt (B, W) = t_j − t_k, valid (B, W).

    times (n,), segment (n,) ids (a window never crosses a change), rows (B,) the rows smoothed.
    Slots outside 0..n−1 or in another segment are invalid (their dt is 0 and is never used).
    """
    n = len(times)
    idx = rows[:, None] + np.arange(-M, M + 1)[None, :]          # (B, W)
    inside = (idx >= 0) & (idx < n)
    idx = np.clip(idx, 0, n - 1)
    valid = inside & (segment[idx] == segment[rows][:, None])
    dt = np.where(valid, times[idx] - times[rows][:, None], 0.0)
    return idx, dt, valid


def fit_candidates(dt: np.ndarray, valid: np.ndarray, Y: np.ndarray, cands) -> tuple[np.ndarray, np.ndarray]:
    """Every candidate's fit at every row: yhat (K, B, d) and the row's own weight lkk (K, B).

    dt, valid (B, W); Y (B, W, d) centred on the rows (Y[:, M] = 0). Closed forms of the first row
    of A⁻¹ (A is 2×2 or 3×3, symmetric): yhat = Σ_r (A⁻¹)_0r T_r, T_r = Σ_j w_j τ_j^r y_j,
    ℓ_kk = (A⁻¹)_00. NaN where the candidate has fewer than p + 2 rows or a singular A. RAW is the
    sample itself: yhat = 0, ℓ_kk = 1 at every row. All half-widths at once (axis L).
    """
    B, W, d = Y.shape
    M = (W - 1) // 2
    K = len(cands)
    yhat = np.full((K, B, d), np.nan)
    lkk_all = np.full((K, B), np.nan)
    ms = sorted({m for p, m in cands if (p, m) != RAW})
    if ms:
        mm = np.array(ms, dtype=np.float64)[:, None, None]                 # (L, 1, 1)
        v = valid[None] & (np.abs(np.arange(W) - M)[None, None, :] <= mm)   # (L, B, W) rows of each window
        h = np.where(v, np.abs(dt)[None], 0.0).max(axis=2, keepdims=True) * (mm + 1) / mm   # (L, B, 1) h_k
        h = np.where(h > 0, h, 1.0)
        tau = dt[None] / h                                                  # (L, B, W)
        tau2 = tau * tau
        u = np.clip(1.0 - tau2 * np.abs(tau), 0.0, None)
        w = np.where(v, u * u * u, 0.0)                                     # tricube, 0 outside
        degrees = [p for p in DEGREES if any(c == (p, m) for c in cands for m in ms)]
        wt1, wt2 = w * tau, w * tau2                                        # w τ, w τ²
        S = [w.sum(axis=2), wt1.sum(axis=2), wt2.sum(axis=2)]               # S_r (L, B)
        if 2 in degrees:
            S += [(wt2 * tau).sum(axis=2), (wt2 * tau2).sum(axis=2)]
        Yz = np.where(valid[..., None], Y, 0.0).transpose(0, 1, 2)          # (B, W, d)
        X = np.stack([w, wt1, wt2], axis=1).reshape(3 * len(ms), B, W).transpose(1, 0, 2)   # (B, 3L, W)
        T = np.matmul(X, Yz).transpose(1, 0, 2).reshape(len(ms), 3, B, d)   # (L, 3, B, d)
        T = [T[:, 0], T[:, 1], T[:, 2]]                                     # T_r (L, B, d)
        count = v.sum(axis=2)                                               # (L, B)
        for p in degrees:
            if p == 1:
                a = (S[2], -S[1])                                           # det · (A⁻¹)_0·
                det = S[0] * S[2] - S[1] ** 2
                scale = S[0] * S[2]
            else:
                a = (S[2] * S[4] - S[3] ** 2, S[2] * S[3] - S[1] * S[4], S[1] * S[3] - S[2] ** 2)
                det = S[0] * a[0] + S[1] * a[1] + S[2] * a[2]
                scale = S[0] * S[2] * S[4]
            ok = (count >= p + 2) & (det > 1e-12 * np.maximum(scale, 1e-300))
            det = np.where(ok, det, 1.0)
            lkk = a[0] / det                                                # (L, B) ℓ_kk
            ok &= lkk < 1.0 - 1e-9
            est = sum(a[r][..., None] * T[r] for r in range(p + 1)) / det[..., None]   # (L, B, d) ŷ_k
            est = np.where(ok[..., None], est, np.nan)
            lkk = np.where(ok, lkk, np.nan)
            for c, (pc, m) in enumerate(cands):
                if pc == p and (pc, m) != RAW:
                    yhat[c], lkk_all[c] = est[ms.index(m)], lkk[ms.index(m)]
    for c, cand in enumerate(cands):
        if cand == RAW:
            yhat[c], lkk_all[c] = 0.0, 1.0
    return yhat, lkk_all


def noise_variance(t: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """σ̂² (d,) of white sample noise in consecutive samples t (n,), Y (n, d) of one segment.

    Two difference-based estimates that err in opposite situations; the smaller is taken (less
    smoothing when in doubt):

    * lag-1 autocovariance of the increments Δ_j = y_{j+1} − y_j (less their mean, the steady
      motion): cov(Δ_j, Δ_{j+1}) = −σ² + cov(Δf_j, Δf_{j+1}), and a smooth or wandering f has the
      latter ≥ 0, so σ̂²_a = max(0, −mean(Δ_j Δ_{j+1})) never takes motion for noise — unless a few
      abrupt events (a manoeuvre between sparse samples) alternate in sign;
    * median absolute pseudo-residual (Gasser): ε_j = (b_j y_{j−1} + a_j y_{j+1}) − y_j with
      a_j = (t_j − t_{j−1}) / (t_{j+1} − t_{j−1}), b_j = 1 − a_j, var ε_j = (1 + a_j² + b_j²) σ² for white
      noise; σ̂²_m = (1.4826 · median|ε_j / √(1 + a_j² + b_j²)|)² ignores a few abrupt events, but takes
      a strongly curved f (vibration) for noise.

    0 with fewer than 3 increments.
    """
    if len(Y) < 4:
        return np.zeros(Y.shape[1])
    D = np.diff(Y, axis=0)                                            # (n−1, d)
    D = D - D.mean(axis=0)
    s_a = np.maximum(0.0, -np.mean(D[:-1] * D[1:], axis=0))
    a = ((t[1:-1] - t[:-2]) / (t[2:] - t[:-2]))[:, None]              # (n−2, 1)
    eps = ((1.0 - a) * Y[:-2] + a * Y[2:] - Y[1:-1]) / np.sqrt(1.0 + a * a + (1.0 - a) ** 2)
    s_m = (1.4826 * np.median(np.abs(eps), axis=0)) ** 2
    return np.minimum(s_a, s_m)


def choose(yhat: np.ndarray, lkk: np.ndarray, sigma2: np.ndarray, cands, allowed=None) -> np.ndarray:
    """(d,) index of the candidate with the least score (module docstring) over the rows where every
    candidate has a fit; RAW (index 0, must be first) when no row has. yhat (K, B, d), lkk (K, B),
    sigma2 (d,); allowed (K, d) bool: the candidates open to each component (default all)."""
    common = ~(np.isnan(lkk).any(axis=0) | np.isnan(yhat).any(axis=(0, 2)))   # (B,)
    if not common.any():
        return np.zeros(yhat.shape[2], dtype=np.int64)
    y, l = yhat[:, common], lkk[:, common, None]                      # (K, b, d), (K, b, 1)
    is_raw = np.array([c == RAW for c in cands])                      # (K,)
    r = -y / np.where(is_raw[:, None, None], 1.0, 1.0 - l)            # leave-one-out residuals (0 − ŷ)/(1 − ℓ_kk)
    score = (r * r).sum(axis=1)                                       # (K, d) CV
    score[is_raw] = 2.0 * sigma2 * y.shape[1]                         # 2 n σ̂²
    if allowed is not None:
        score = np.where(allowed, score, np.inf)
    return np.argmin(score, axis=0)


def smooth_rows(dt: np.ndarray, valid: np.ndarray, Y: np.ndarray, cands, sigma2, allowed=None) -> tuple[np.ndarray, np.ndarray]:
    """ŷ (B, d) of the block's rows with the block's choice (d,); 0 (the sample itself) where it has no fit.
    dt, valid (B, W) and Y (B, W, d) as for fit_candidates; sigma2 (d,) and allowed as for choose."""
    yhat, lkk = fit_candidates(dt, valid, Y, cands)
    ch = choose(yhat, lkk, sigma2, cands, allowed)
    est = np.take_along_axis(yhat, ch[None, None, :], axis=0)[0]     # (B, d)
    return np.nan_to_num(est, nan=0.0), ch


def gyro_increment(w0, w1, dt: float, w_before=None, dt_before: float = 0.0, w_after=None, dt_after: float = 0.0) -> np.ndarray:
    """Δq = exp(θ) (4,), the body rotation from the sample with rate ω_0 to the next (ω_1, Δt later).

    θ = ∫ ω over the step, ω interpolated through the samples (the coning term is neglected)::

        trapezoid                          θ = ½(ω_0 + ω_1) Δt
        with ω_{−1} from Δt₋ before ω_0    θ = a ω_{−1} + b ω_0 + c ω_1, the quadratic through the three:
            a = −Δt³ / (6 Δt₋ (Δt₋ + Δt)),   b = Δt² / (6 Δt₋) + Δt / 2,   c = (Δt²/3 + Δt₋ Δt/2) / (Δt₋ + Δt)
            (regular: (−1, 8, 5) Δt / 12)
        and ω_2 from Δt₊ after ω_1         the cubic through the four, integrated exactly by 2-point
                                           Gauss–Legendre: θ = ½Δt (p(g₋) + p(g₊)), g± = ½Δt (1 ± 1/√3)
            (regular: (−1, 13, 13, −1) Δt / 24)

    The three-point rule needs no later sample (the store uses it for the newest step) and quarters
    the trapezoid's error on vibration: 2.8 % instead of 6.5 % of the step at 14 Hz sampled at
    100 Hz, 14 % instead of 20 % at 12 Hz / 50 Hz. But it is one-sided: its error is out of phase
    with the motion, which delays the integrated attitude by ≈ 1 ms at 50 Hz (and so the capture
    latency estimated against it, bench_latency.py). The centred four-point rule has neither, and the
    store switches to it as soon as the next sample is there. The identity when ω_0 or ω_1 is missing
    (NaN) or Δt ≤ 0; the trapezoid when ω_{−1} is missing; the three-point rule when ω_2 is missing.
    """
    w0 = np.asarray(w0, dtype=np.float64)
    w1 = np.asarray(w1, dtype=np.float64)
    if dt <= 0 or not (np.all(np.isfinite(w0)) and np.all(np.isfinite(w1))):
        return np.array([1.0, 0.0, 0.0, 0.0])
    has_before = w_before is not None and dt_before > 0 and np.all(np.isfinite(w_before))
    if has_before and w_after is not None and dt_after > 0 and np.all(np.isfinite(w_after)):
        x = np.array([-float(dt_before), 0.0, float(dt), float(dt) + float(dt_after)])     # nodes (4,)
        W = np.stack([np.asarray(w_before, dtype=np.float64), w0, w1, np.asarray(w_after, dtype=np.float64)])
        g = 0.5 * dt * (1.0 + np.array([-1.0, 1.0]) / np.sqrt(3.0))                        # Gauss points (2,)
        L = np.ones((2, 4))                                                                 # Lagrange basis at g
        for i in range(4):
            for j in range(4):
                if i != j:
                    L[:, i] *= (g - x[j]) / (x[i] - x[j])
        return quat_exp(0.5 * dt * (L.sum(axis=0) @ W))
    if has_before:
        h1, h2 = float(dt_before), float(dt)
        a = -h2 ** 3 / (6.0 * h1 * (h1 + h2))
        b = h2 * h2 / (6.0 * h1) + 0.5 * h2
        c = (h2 * h2 / 3.0 + 0.5 * h1 * h2) / (h1 + h2)
        return quat_exp(a * np.asarray(w_before, dtype=np.float64) + b * w0 + c * w1)
    return quat_exp(0.5 * (w0 + w1) * dt)


def smooth_vector_rows(times, segment, values, rows, cands, allowed=None) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed values (B, d) of rows (B,) of a vector series and the choice (d,): times (n,),
    segment (n,), values (n, d) — the rows with their windows' context; σ̂² from all of them in
    the middle row's segment; allowed as for choose."""
    M = max(m for _, m in cands)
    idx, dt, valid = window_rows(times, segment, rows, M)
    Y = values[idx] - values[rows][:, None, :]                       # (B, W, d) y_j − y_k
    same = segment == segment[rows[len(rows) // 2]]                  # a contiguous run
    sigma2 = noise_variance(times[same], values[same])
    est, ch = smooth_rows(dt, valid, Y, cands, sigma2, allowed)
    return values[rows] + est, ch


# (a ⊗ b)_i = Σ_jk _QMUL[i, j·4 + k] a_j b_k (Hamilton product as one matrix product; = quat_multiply)
_QMUL = np.zeros((4, 16))
for _i, _j, _k, _s in ((0, 0, 0, 1), (0, 1, 1, -1), (0, 2, 2, -1), (0, 3, 3, -1), (1, 0, 1, 1), (1, 1, 0, 1),
                       (1, 2, 3, 1), (1, 3, 2, -1), (2, 0, 2, 1), (2, 1, 3, -1), (2, 2, 0, 1), (2, 3, 1, 1),
                       (3, 0, 3, 1), (3, 1, 2, 1), (3, 2, 1, -1), (3, 3, 0, 1)):
    _QMUL[_i, 4 * _j + _k] = _s


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊗ b of (n, 4) quaternions (or one (4,) with (n, 4)): quat_multiply in two numpy calls."""
    a, b = np.broadcast_arrays(a, b)
    return (a[:, :, None] * b[:, None, :]).reshape(-1, 16) @ _QMUL.T


def smooth_attitude_rows(times, segment, q, P, rows, cands, allowed=None) -> tuple[np.ndarray, np.ndarray]:
    """Rate-aided smoothed attitudes (B, 4) of rows (B,) and the choice (3,): q (n, 4) samples,
    P (n, 4) integrated gyro (constant where there are no rates), times (n,), segment (n,).

    One anchor row c per segment (the middle block row of it): G = q_c ⊗ P_c⁻¹, q̃_j = G ⊗ P_j,
    e_j = log(q̃_j⁻¹ ⊗ q_j) (n, 3), smoothed as vectors (y_kj = e_j − e_k), q̂_k = q̃_k ⊗ exp(ê_k).
    With a per-row anchor (q̃_kj = q_k ⊗ P_k⁻¹ ⊗ P_j) this is the same to first order in e, for n
    instead of B·W quaternion products.
    """
    n = len(times)
    anchor = np.arange(n)                                            # rows outside the block's segments: themselves
    for sg in np.unique(segment[rows]):
        mine = rows[segment[rows] == sg]
        anchor[segment == sg] = mine[len(mine) // 2]
    G = _qmul(q[anchor], quat_conj(P[anchor]))                       # (n, 4) q_c ⊗ P_c⁻¹
    q_gyro = _qmul(G, P)                                             # (n, 4) q̃_j
    e = quat_log(_qmul(quat_conj(q_gyro), q))                        # (n, 3) e_j
    e_hat, ch = smooth_vector_rows(times, segment, e, rows, cands, allowed)   # (B, 3)
    qs = _qmul(q_gyro[rows], quat_exp(e_hat))
    return qs / np.linalg.norm(qs, axis=-1, keepdims=True), ch
