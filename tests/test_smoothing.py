"""dmtrack.geometry.smoothing: local polynomial fits, the window choice, rate-aided attitudes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dmtrack.geometry.rotations import euler_to_quat, quat_conj, quat_exp, quat_log, quat_multiply
from dmtrack.geometry.smoothing import (
    RAW,
    _qmul,
    candidates,
    choose,
    fit_candidates,
    gyro_increment,
    noise_variance,
    smooth_attitude_rows,
    smooth_vector_rows,
    window_rows,
)


def _smooth_all(t, y, max_halfwidth=32, block=32):
    """Smooth a whole vector series block by block (as the store does), one segment."""
    cands = candidates(max_halfwidth)
    seg = np.zeros(len(t), dtype=np.int64)
    out, choices = np.empty_like(y), []
    for a in range(0, len(t), block):
        est, ch = smooth_vector_rows(t, seg, y, np.arange(a, min(a + block, len(t))), cands)
        out[a:a + block] = est
        choices.append([cands[c] for c in ch])
    return out, choices


def _angle_deg(qa, qb):
    return np.degrees(np.linalg.norm(quat_log(quat_multiply(quat_conj(qa), qb)), axis=-1))


def test_quat_log_exp_known_values_and_round_trip():
    q = quat_exp(np.array([0.0, 0.0, math.pi / 2]))
    assert np.allclose(q, [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)], atol=1e-15)
    r = np.array([[0.3, -0.2, 1.1], [1e-14, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert np.allclose(quat_log(quat_exp(r)), r, atol=1e-15)
    assert np.allclose(quat_log(-quat_exp(r)), r, atol=1e-15)   # q and −q are the same rotation
    a, b = np.random.default_rng(1).normal(size=(2, 9, 4))
    assert np.allclose(_qmul(a, b), quat_multiply(a, b), atol=1e-14)
    assert np.allclose(_qmul(a[0], b), quat_multiply(a[0], b), atol=1e-14)


def test_gyro_increment_is_the_body_rotation_and_identity_without_rates():
    w = np.array([0.2, -0.1, 0.5])
    # constant rate over 0.02 s: exp(ω Δt), here by hand: angle |ω|Δt about ω/|ω|
    ang = np.linalg.norm(w) * 0.02
    expect = np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * w / np.linalg.norm(w)])
    assert np.allclose(gyro_increment(w, w, 0.02), expect, atol=1e-15)
    assert np.allclose(gyro_increment(w, -w, 0.02), [1, 0, 0, 0])                  # trapezoid: mean 0
    assert np.array_equal(gyro_increment([np.nan] * 3, w, 0.02), [1.0, 0.0, 0.0, 0.0])
    # with the sample before: the quadratic through three rates, exact for ω(t) = 1 + 2t + 3t² about x,
    # samples at t = 0, 0.02, 0.05 (irregular): ∫_0.02^0.05 ω dt = [t + t² + t³] = 0.032217 rad
    rate = lambda t: np.array([1 + 2 * t + 3 * t * t, 0.0, 0.0])   # noqa: E731
    dq = gyro_increment(rate(0.02), rate(0.05), 0.03, rate(0.0), 0.02)
    assert quat_log(dq)[0] == pytest.approx(0.032217, abs=1e-12)
    assert quat_log(gyro_increment(rate(0.02), rate(0.05), 0.03))[0] == pytest.approx(0.5 * 0.03 * (rate(0.02)[0] + rate(0.05)[0]))
    # with the sample after too: the cubic through four rates, exact for ω(t) = 1 + 2t + 3t² + 40t³,
    # samples at t = 0, 0.02, 0.05, 0.06: ∫_0.02^0.05 ω dt = [t + t² + t³ + 10t⁴] = 0.032217 + 10(0.05⁴ − 0.02⁴)
    rate3 = lambda t: np.array([0.0, 1 + 2 * t + 3 * t * t + 40 * t ** 3, 0.0])   # noqa: E731
    dq = gyro_increment(rate3(0.02), rate3(0.05), 0.03, rate3(0.0), 0.02, rate3(0.06), 0.01)
    assert quat_log(dq)[1] == pytest.approx(0.032217 + 10 * (0.05 ** 4 - 0.02 ** 4), abs=1e-12)


def test_the_store_integrates_the_gyro_without_delaying_it():
    """A 12 Hz roll vibration sampled at 50 Hz: P (the store's integrated gyro) against the true angle.
    The one-sided three-point rule alone lags it by ≈ 1 ms; the store redoes each step with the
    centred rule once the next rate is there, so the lag (regressed on the rate) is ≪ 1 ms."""
    from mav.telemetry import TelemetryStore

    store = TelemetryStore()
    A, f = math.radians(0.5), 12.0
    t = 100.0 + np.arange(200) * 0.02
    for tk in t:
        a = A * math.sin(2 * math.pi * f * (tk - 100.0))
        rate = (A * 2 * math.pi * f * math.cos(2 * math.pi * f * (tk - 100.0)), 0.0, 0.0)
        store.add_attitude(tk, (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0), rates=rate)
    P = store.attitude.values[:, 7:11]
    roll_gyro = 2 * np.arctan2(P[:, 1], P[:, 0])                      # integrated from 0 at t = 100
    roll = A * np.sin(2 * np.pi * f * (t - 100.0))
    w = A * 2 * np.pi * f * np.cos(2 * np.pi * f * (t - 100.0))
    err = roll_gyro[:-1] - roll[:-1]                                   # the newest step is still one-sided
    lag = -np.sum(err * w[:-1]) / np.sum(w[:-1] ** 2)
    assert abs(lag) < 2e-4, lag


def test_fits_equal_weighted_least_squares_and_loo_equals_a_refit():
    # irregular times, a segment break at row 60: each fit against an independent lstsq, and the
    # r_k = (y_k − ŷ_k)/(1 − ℓ_kk) shortcut against refitting without the row
    rng = np.random.default_rng(0)
    n, M = 80, 8
    t = np.cumsum(rng.uniform(0.015, 0.025, n))
    seg = np.zeros(n, dtype=np.int64)
    seg[60:] = 1
    y = rng.normal(size=(n, 2))
    cands = candidates(M)
    rows = np.arange(n)
    idx, dt, valid = window_rows(t, seg, rows, M)
    yhat, lkk = fit_candidates(dt, valid, y[idx] - y[rows][:, None], cands)
    checked = 0
    for c, (p, m) in enumerate(cands):
        if (p, m) == RAW:
            assert np.all(yhat[c] == 0) and np.all(lkk[c] == 1)
            continue
        for k in rows:
            j = np.arange(max(k - m, 0), min(k + m + 1, n))
            j = j[seg[j] == seg[k]]
            if len(j) < p + 2:
                assert np.isnan(yhat[c, k]).all()
                continue
            h = np.abs(t[j] - t[k]).max() * (m + 1) / m
            tau = (t[j] - t[k]) / h
            w = (1 - np.abs(tau) ** 3) ** 3
            X = np.vander(tau, p + 1, increasing=True)
            ell = np.linalg.solve(X.T @ (w[:, None] * X), (X * w[:, None]).T)[0]
            assert np.allclose(ell @ y[j] - y[k], yhat[c, k], atol=1e-12)
            assert lkk[c, k] == pytest.approx(ell[list(j).index(k)], abs=1e-12)
            rest = j[j != k]
            tr = (t[rest] - t[k]) / h
            Xr = np.vander(tr, p + 1, increasing=True) * np.sqrt((1 - np.abs(tr) ** 3) ** 3)[:, None]
            beta = np.linalg.lstsq(Xr, np.sqrt((1 - np.abs(tr) ** 3) ** 3)[:, None] * y[rest], rcond=None)[0]
            assert np.allclose((y[k] - beta[0]), -yhat[c, k] / (1 - lkk[c, k]), atol=1e-10)
            checked += 1
    assert checked > 500


def test_choice_by_hand():
    # RAW and one smoother, two rows, one component: ŷ = 0.1, −0.2 with ℓ_kk = 0.5 give
    # r = −ŷ/(1 − ℓ) = −0.2, 0.4, CV = 0.04 + 0.16 = 0.20; RAW scores 2·n·σ² = 4σ²
    cands = [RAW, (1, 2)]
    yhat = np.array([[[0.0], [0.0]], [[0.1], [-0.2]]])
    lkk = np.array([[1.0, 1.0], [0.5, 0.5]])
    assert choose(yhat, lkk, np.array([0.04]), cands)[0] == 0       # 0.16 < 0.20: keep the samples
    assert choose(yhat, lkk, np.array([0.06]), cands)[0] == 1       # 0.24 > 0.20: smooth
    assert choose(yhat, lkk, np.array([0.05]), cands)[0] == 0       # a tie keeps the samples
    # a row where a candidate has no fit is left out of every score
    yhat2 = np.concatenate([yhat, [[[0.0]], [[np.nan]]]], axis=1)
    lkk2 = np.concatenate([lkk, [[1.0], [np.nan]]], axis=1)
    assert choose(yhat2, lkk2, np.array([0.06]), cands)[0] == 1
    # allowed: the smoother closed to the component
    assert choose(yhat, lkk, np.array([0.06]), cands, np.array([[True], [False]]))[0] == 0


def test_noise_variance_finds_white_noise_and_not_motion():
    rng = np.random.default_rng(2)
    t = np.arange(96) * 0.02
    est = [noise_variance(t, rng.normal(0, 0.1, (96, 1)))[0] for _ in range(200)]
    assert np.sqrt(np.mean(est)) == pytest.approx(0.1, rel=0.15)
    line = np.stack([3.0 * t, -t * t], axis=1)                      # smooth motion, no noise
    assert np.all(noise_variance(t, line) == 0.0)
    walk = np.cumsum(rng.normal(0, 0.1, (96, 1)), axis=0)           # wandering, no white noise
    assert noise_variance(t, walk)[0] < 0.3 * 0.1 ** 2
    assert np.all(noise_variance(t[:3], line[:3]) == 0.0)           # too few increments


def test_known_polynomial_plus_white_noise_is_smoothed():
    rng = np.random.default_rng(3)
    t = np.arange(400) * 0.02                                       # 50 Hz, 8 s
    f = np.stack([0.3 + 0.2 * t - 0.05 * t * t, np.sin(0.5 * t)], axis=1)
    y = f + rng.normal(0, 0.05, f.shape)
    out, choices = _smooth_all(t, y)
    inner = slice(32, -32)
    raw_rms = np.sqrt(np.mean((y[inner] - f[inner]) ** 2))
    rms = np.sqrt(np.mean((out[inner] - f[inner]) ** 2))
    assert raw_rms == pytest.approx(0.05, rel=0.1)
    # a 65-sample tricube window leaves ≈ 0.15 of the noise; blocks scored alone sometimes pick a
    # narrower one (leave-one-out's own noise), hence ≈ 0.3
    assert rms < 0.35 * raw_rms
    widths = [m for ch in choices for _, m in ch]
    assert np.mean(np.array(widths) >= 16) >= 0.6 and min(widths) >= 2


def test_12hz_vibration_with_low_noise_keeps_its_amplitude():
    rng = np.random.default_rng(4)
    t = np.arange(400) * 0.01                                       # 100 Hz
    A = math.radians(0.35)
    f = A * np.sin(2 * math.pi * 12 * t)[:, None]
    y = f + rng.normal(0, math.radians(0.01), f.shape)
    out, choices = _smooth_all(t, y)
    basis = np.stack([np.sin(2 * math.pi * 12 * t), np.cos(2 * math.pi * 12 * t)], axis=1)
    amp = np.linalg.norm(np.linalg.lstsq(basis, out[:, 0], rcond=None)[0])
    assert amp == pytest.approx(A, rel=0.05)
    assert all(m <= 2 for ch in choices for _, m in ch)             # RAW or the narrowest windows
    assert np.sqrt(np.mean((out - f) ** 2)) <= 1.05 * np.sqrt(np.mean((y - f) ** 2))


def test_noise_free_samples_are_kept_exactly():
    t = np.arange(200) * 0.02
    y = np.stack([np.sin(2 * math.pi * 3 * t), np.cos(7 * t) * t], axis=1)
    out, choices = _smooth_all(t, y)
    assert np.array_equal(out, y) and all(c == RAW for ch in choices for c in ch)


def _vibrating_flight(n=1000, rate=100.0, seed=5, angle_noise_deg=0.05, rate_noise_dps=0.3):
    """Attitude with a 20°/s yaw turn and 0.35° roll/pitch vibration at 9-12 Hz: truth, noisy q, rates."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    vib = math.radians(0.35)

    def attitude(tt):
        return euler_to_quat(vib * np.sin(2 * math.pi * 12 * tt), 0.05 + vib * np.sin(2 * math.pi * 9 * tt + 1.0),
                             math.radians(20) * tt)

    q_true = attitude(t)
    # body rates of the truth: ω = log(q_k⁻¹ q_{k+1}) / Δt on a fine grid, read at the sample times
    tf = np.linspace(0, t[-1], 40 * n)
    qf = attitude(tf)
    wf = quat_log(quat_multiply(quat_conj(qf[:-1]), qf[1:])) / np.diff(tf)[:, None]
    w = np.stack([np.interp(t, tf[:-1] + 0.5 * np.diff(tf), wf[:, i]) for i in range(3)], axis=1)
    w += rng.normal(0, math.radians(rate_noise_dps), w.shape)
    s = math.radians(angle_noise_deg)
    q = quat_multiply(q_true, quat_exp(rng.normal(0, 1, (n, 3)) * np.array([s, s, 2 * s])))
    return t, q_true, q, w


def _integrate(t, w):
    P = np.empty((len(t), 4))
    P[0] = (1.0, 0.0, 0.0, 0.0)
    for k in range(len(t) - 1):
        before = (w[k - 1], t[k] - t[k - 1]) if k else (None, 0.0)
        p = quat_multiply(P[k], gyro_increment(w[k], w[k + 1], t[k + 1] - t[k], *before))
        P[k + 1] = p / np.linalg.norm(p)
    return P


def _smooth_attitude_all(t, q, P, block=32):
    cands = candidates(32)
    seg = np.zeros(len(t), dtype=np.int64)
    out = np.empty_like(q)
    for a in range(0, len(t), block):
        out[a:a + block], _ = smooth_attitude_rows(t, seg, q, P, np.arange(a, min(a + block, len(t))), cands)
    return out


def test_rate_aided_attitude_removes_angle_noise_and_keeps_vibration():
    t, q_true, q, w = _vibrating_flight()
    inner = slice(40, -40)
    raw = _angle_deg(q_true[inner], q[inner])
    aided = _angle_deg(q_true[inner], _smooth_attitude_all(t, q, _integrate(t, w))[inner])
    plain = _angle_deg(q_true[inner], _smooth_attitude_all(t, q, np.tile([1.0, 0, 0, 0], (len(t), 1)))[inner])
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))   # noqa: E731
    # raw: |(σ, σ, 2σ)| = √6·0.05° ≈ 0.12° RMS; the gyro keeps the 0.35° vibration, so the angle
    # noise averages out (≈ 0.36 of raw); smoothing the angles alone can remove the yaw noise only
    # (→ √2/√6 ≈ 0.58 of raw at best)
    assert rms(raw) == pytest.approx(0.05 * math.sqrt(6), rel=0.1)
    assert rms(aided) < 0.45 * rms(raw)
    assert 0.55 * rms(raw) < rms(plain) < 0.75 * rms(raw)
    assert rms(plain) > 1.5 * rms(aided)
    # and the frame-to-frame motion (what the CMC homography sees) is closer to the truth
    fr = slice(40, -40, 2)   # ≈ 25 Hz frames
    d = lambda qq: quat_log(quat_multiply(quat_conj(qq[fr][:-1]), qq[fr][1:]))   # noqa: E731
    qs = _smooth_attitude_all(t, q, _integrate(t, w))
    assert rms(d(qs) - d(q_true)) < 0.5 * rms(d(q) - d(q_true))


def test_attitude_without_noise_is_kept_and_rates_that_do_not_match_do_no_harm():
    t, q_true, _, w = _vibrating_flight(angle_noise_deg=0.0)
    P = _integrate(t, w)
    assert np.max(_angle_deg(q_true, _smooth_attitude_all(t, q_true, P))) < 1e-6
    # rates of another flight (scrambled): the residual is rough and the samples are kept or
    # barely touched
    t2, q2, qn, _ = _vibrating_flight(seed=9)
    bad = _integrate(t2, np.random.default_rng(0).permutation(w))
    e_raw = _angle_deg(q2, qn)
    e_bad = _angle_deg(q2, _smooth_attitude_all(t2, qn, bad))
    assert np.sqrt(np.mean(e_bad ** 2)) <= 1.05 * np.sqrt(np.mean(e_raw ** 2))
