"""The true vehicle (and gimbal) motion, sampled densely and interpolated at any time.

Time ``τ`` is simulation time in seconds, ``unix = unix_start + τ``; frame 1 is stamped at τ = 0.

Model
-----
1. A horizontal path from a course/speed profile per flight kind, integrated at ``DT`` (2 ms):
   ``ṗ = v(τ) [cos χ(τ), sin χ(τ), 0]`` (orbit: closed form on the circle), altitude fixed.
2. The attitude a multirotor needs to fly it: with the acceleration ``a`` (NED, low-passed to the
   ~0.1 s bandwidth of an attitude controller) the specific force is ``f = a - g e_z``, the body z
   axis is ``z_b = -f / |f|`` (thrust along -z_b), and with the commanded yaw ψ
   ``y_b = normalise(z_b × [cos ψ, sin ψ, 0])``, ``x_b = y_b × z_b``, ``R_ned_body = [x_b y_b z_b]``.
3. Disturbances on top: ``R = R_fly · Rzyx(vibration + steps)``, where vibration is a sum of
   6–14 Hz sinusoids and steps are abrupt (~0.12 s rise) yaw/roll/pitch changes (any kind with
   yaw_steps_deg / roll_steps_deg); the commanded yaw may carry a sinusoidal oscillation
   (yaw_osc_deg, yaw_osc_period_s) and a constant rate (yaw_rate_dps).
4. Real-attitude mode replaces 2–3 with the log's roll/pitch/yaw, and 1's velocity with the log's
   horizontal velocity where the log has one.
5. A soft (damped) camera mount may wobble relative to the airframe (``mount_wobble_deg``, fixed
   mounts only): roll/pitch/yaw of the camera against the body, each a band-limited 2–5 Hz signal
   of that RMS, ``R_ned_cam = R_ned_body · Rzyx(wobble) · R_body_cam``. The autopilot's ATTITUDE
   does not see it (it measures the airframe), so the telemetry homography misses this rotation
   while the image shows it — the case where telemetry-only CMC fails.
6. A gimbal holds an earth-frame camera attitude (pitch, and yaw following the vehicle through a
   0.5 s low-pass or pointing at the point of interest) plus a slow residual; its quaternion
   rotates the nominal camera frame, ``R_ned_cam = R(q_earth) C0``.

Body rates (ATTITUDE rollspeed…) are ``ω = vee(Rᵀ Ṙ)`` by finite differences.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.sim.config import ScenarioConfig
from companion.sim.reallog import AttitudeLog
from dmtrack.geometry.rotations import euler_to_matrix, euler_to_quat, matrix_to_euler

__all__ = ["DT", "Trajectory", "build_trajectory", "smooth_noise"]

DT = 0.002
G = 9.80665
WOBBLE_HZ = (2.0, 5.0)  # band of a soft camera mount's wobble (ScenarioConfig.mount_wobble_deg)


def smooth_noise(rng: np.random.Generator, t: np.ndarray, rms: float, f_lo: float, f_hi: float, n: int = 6) -> np.ndarray:
    """Band-limited random signal: sum of n sinusoids with random frequencies in [f_lo, f_hi] Hz
    and phases, scaled to RMS ``rms``. Deterministic for the rng state."""
    if rms <= 0:
        return np.zeros_like(t)
    f = rng.uniform(f_lo, f_hi, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    amp = rng.uniform(0.5, 1.0, n)
    s = np.sum(amp[:, None] * np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None]), axis=0)
    return s * (rms / math.sqrt(np.sum(amp ** 2) / 2))


def _gauss_lowpass(x: np.ndarray, sigma_s: float) -> np.ndarray:
    """Gaussian low-pass along axis 0 (edges padded by reflection)."""
    if sigma_s <= 0:
        return x
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(x, sigma_s / DT, axis=0, mode="nearest")


def _first_order_lag(x: np.ndarray, tau: float) -> np.ndarray:
    """y' = (x - y) / tau, forward Euler at DT."""
    y = np.empty_like(x)
    y[0] = x[0]
    k = DT / max(tau, DT)
    for i in range(1, len(x)):
        y[i] = y[i - 1] + k * (x[i] - y[i - 1])
    return y


@dataclass
class Trajectory:
    """Dense samples of the true motion on ``t`` (K,) with step DT.

    pos (K, 3) NED m; vel (K, 3) m/s; rpy (K, 3) rad (yaw unwrapped); omega (K, 3) body rad/s;
    gimbal_rpy (K, 3) earth-frame camera attitude of the gimbal (or None); poi (3,) NED point of
    interest (orbit centre / scene centre); wobble_rpy (K, 3) the camera's rotation against the
    airframe on a soft mount (roll, pitch, yaw; None: rigid mount; never in the telemetry).
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    rpy: np.ndarray
    omega: np.ndarray
    gimbal_rpy: np.ndarray | None
    poi: np.ndarray
    wobble_rpy: np.ndarray | None = None

    def _interp(self, arr: np.ndarray, times) -> np.ndarray:
        times = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if times.min() < self.t[0] - 1e-9 or times.max() > self.t[-1] + 1e-9:
            raise ValueError(f"time outside the trajectory [{self.t[0]:.3f}, {self.t[-1]:.3f}] s")
        return np.stack([np.interp(times, self.t, arr[:, i]) for i in range(arr.shape[1])], axis=1)

    def position(self, times) -> np.ndarray:
        return self._interp(self.pos, times)

    def velocity(self, times) -> np.ndarray:
        return self._interp(self.vel, times)

    def attitude(self, times) -> np.ndarray:
        """(N, 3) roll, pitch, yaw (yaw unwrapped) — wrap before writing."""
        return self._interp(self.rpy, times)

    def body_rates(self, times) -> np.ndarray:
        return self._interp(self.omega, times)

    def R_ned_body(self, times) -> np.ndarray:
        a = self.attitude(times)
        return euler_to_matrix(a[:, 0], a[:, 1], a[:, 2])

    def R_body_mount(self, times) -> np.ndarray:
        """(N, 3, 3) the camera mount's rotation against the airframe (identity on a rigid mount)."""
        n = len(np.atleast_1d(times))
        if self.wobble_rpy is None:
            return np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        w = self._interp(self.wobble_rpy, times)
        return euler_to_matrix(w[:, 0], w[:, 1], w[:, 2])

    def gimbal_attitude(self, times) -> np.ndarray:
        if self.gimbal_rpy is None:
            raise ValueError("no gimbal in this trajectory")
        return self._interp(self.gimbal_rpy, times)

    def gimbal_quat_earth(self, times) -> np.ndarray:
        g = self.gimbal_attitude(times)
        return euler_to_quat(g[:, 0], g[:, 1], g[:, 2])


def _course_speed_profile(cfg: ScenarioConfig, t: np.ndarray, rng: np.random.Generator):
    """Course χ(τ) (rad) and speed v(τ) (m/s) for the straight-line kinds."""
    fl = cfg.flight
    chi0 = math.radians(fl.heading_deg)
    n = len(t)
    if fl.kind == "hover":
        return np.full(n, chi0), np.zeros(n)
    if fl.kind == "drift":
        return np.full(n, chi0), np.full(n, fl.speed_mps)
    if fl.kind == "highway":
        v = fl.speed_mps * (1 + 0.08 * smooth_noise(rng, t, 1.0, 0.02, 0.1, 3))
        chi = chi0 + math.radians(1.0) * smooth_noise(rng, t, 1.0, 0.02, 0.08, 3)
        return chi, v
    if fl.kind == "survey":
        # lawn-mower: legs of leg_s seconds joined by 180° turns of turn_s seconds, alternating side
        leg_s, turn_s = 45.0, 9.0
        phase = np.mod(t - t[0] + rng.uniform(0, leg_s * 0.3), leg_s + turn_s)
        turning = phase > leg_s
        k = np.floor((t - t[0]) / (leg_s + turn_s))
        side = np.where(np.mod(k, 2) == 0, 1.0, -1.0)
        chi_rate = np.where(turning, side * math.pi / turn_s, 0.0)
        chi = chi0 + np.cumsum(chi_rate) * DT
        v = np.full(n, fl.speed_mps)
        return chi, v
    if fl.kind == "aggressive":
        # speed steps between slow and fast, limited by accel_mps2; course changes in bursts
        v_cmd = np.empty(n)
        cur = fl.speed_mps
        next_change = t[0]
        for i, ti in enumerate(t):
            if ti >= next_change:
                cur = float(rng.choice([1.5, fl.speed_mps, fl.speed_mps + 5.0]))
                next_change = ti + rng.uniform(1.0, 2.5)
            v_cmd[i] = cur
        v = np.empty(n)
        v[0] = fl.speed_mps
        dv = max(fl.accel_mps2, 0.5) * DT
        for i in range(1, n):
            v[i] = v[i - 1] + np.clip(v_cmd[i] - v[i - 1], -dv, dv)
        chi_rate = math.radians(25.0) * smooth_noise(rng, t, 1.0, 0.05, 0.3, 4)
        chi = chi0 + np.cumsum(chi_rate) * DT
        return chi, v
    raise ValueError(f"unknown flight kind {fl.kind!r}; valid: hover, drift, survey, highway, orbit, aggressive")


def _steps(rng: np.random.Generator, t: np.ndarray, amplitude: float, every_s: float, rise_s: float = 0.12) -> np.ndarray:
    """Abrupt steps: a random walk of ±amplitude jumps at Poisson times, each a smooth ramp."""
    out = np.zeros_like(t)
    if amplitude <= 0:
        return out
    ti = t[0] + rng.exponential(every_s)
    level = 0.0
    while ti < t[-1]:
        jump = rng.choice([-1.0, 1.0]) * amplitude * rng.uniform(0.6, 1.2)
        # keep steps from accumulating without bound
        if abs(level + jump) > 2 * amplitude:
            jump = -jump
        ramp = np.clip((t - ti) / rise_s, 0.0, 1.0)
        out += jump * (3 * ramp ** 2 - 2 * ramp ** 3)
        level += jump
        ti += rng.exponential(every_s) + rise_s
    return out


def _pulses(rng: np.random.Generator, t: np.ndarray, amplitude: float, every_s: float, width_s: float = 0.25) -> np.ndarray:
    """Attitude disturbances that come back: raised-cosine pulses of ±amplitude."""
    out = np.zeros_like(t)
    if amplitude <= 0:
        return out
    ti = t[0] + rng.exponential(every_s)
    while ti < t[-1]:
        a = rng.choice([-1.0, 1.0]) * amplitude * rng.uniform(0.5, 1.0)
        x = (t - ti) / width_s
        inside = (x >= 0) & (x <= 1)
        out[inside] += a * 0.5 * (1 - np.cos(2 * np.pi * x[inside]))
        ti += rng.exponential(every_s) + width_s
    return out


def _attitude_from_accel(acc: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """R_ned_body (K, 3, 3) of a multirotor producing specific force acc - g with heading yaw."""
    f = acc - np.array([0.0, 0.0, G])
    z_b = -f / np.linalg.norm(f, axis=1, keepdims=True)
    x_c = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b, axis=1, keepdims=True)
    x_b = np.cross(y_b, z_b)
    return np.stack([x_b, y_b, z_b], axis=2)


def _body_rates(R: np.ndarray) -> np.ndarray:
    """ω_body (K, 3) = vee(R_kᵀ R_{k+1} - I)/DT, central values by averaging neighbours."""
    M = np.einsum("kji,kjl->kil", R[:-1], R[1:])
    w = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], axis=1) / (2 * DT)
    w = np.concatenate([w[:1], w], axis=0)
    return 0.5 * (w + np.concatenate([w[1:], w[-1:]], axis=0))


def build_trajectory(
    cfg: ScenarioConfig, t_start: float, t_end: float, rng: np.random.Generator, real: AttitudeLog | None = None
) -> Trajectory:
    """Dense true motion over [t_start, t_end] (sim seconds), one margin second each side."""
    fl = cfg.flight
    t = np.arange(t_start - 1.0, t_end + 1.0 + DT, DT)
    n = len(t)
    alt = fl.altitude_m
    real_rpy = real_vel = None
    if real is not None:
        real_rpy, real_vel = real.sample(t, cfg.attitude_offset_s)

    poi = np.array([0.0, 0.0, 0.0])
    yaw_cmd = None
    if fl.kind == "orbit":
        r = fl.orbit_radius_m
        omega = fl.speed_mps / r
        theta0 = math.radians(fl.heading_deg) + rng.uniform(-0.3, 0.3)
        theta = theta0 + omega * (t - t[0])
        pos = np.stack([r * np.cos(theta), r * np.sin(theta), np.full(n, -alt)], axis=1)
        vel = np.stack([-r * omega * np.sin(theta), r * omega * np.cos(theta), np.zeros(n)], axis=1)
        if cfg.gimbal is not None:
            yaw_cmd = theta + math.pi / 2  # nose along the (counter-clockwise) track
        else:
            yaw_cmd = theta + math.pi  # nose (and the fixed camera) at the centre
        if real_vel is not None:
            real_vel = None  # an orbit keeps its circle; only the log's attitude is used
    else:
        chi, v = _course_speed_profile(cfg, t, rng)
        vel = np.stack([v * np.cos(chi), v * np.sin(chi), np.zeros(n)], axis=1)
        if real_vel is not None:
            vel = np.concatenate([real_vel[:, :2], np.zeros((n, 1))], axis=1)
        pos = np.cumsum(vel, axis=0) * DT
        # anchor: the vehicle is at the NED origin's horizontal position at τ = 0 minus a
        # random offset, so scenes differ by seed but the action happens near home
        i0 = int(np.argmin(np.abs(t)))
        pos -= pos[i0]
        pos[:, 2] = -alt
        if fl.kind in ("hover", "drift"):
            pos[:, 0] += smooth_noise(rng, t, fl.hover_drift_m, 0.03, 0.2, 4)
            pos[:, 1] += smooth_noise(rng, t, fl.hover_drift_m, 0.03, 0.2, 4)
            pos[:, 2] += smooth_noise(rng, t, fl.hover_drift_m * 0.5, 0.03, 0.2, 3)
            vel = np.gradient(pos, DT, axis=0)
            yaw_cmd = chi + math.radians(2.0) * smooth_noise(rng, t, 1.0, 0.02, 0.1, 3)
        else:
            yaw_cmd = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0])) if real_vel is None else chi
            if fl.kind == "highway":
                yaw_cmd = chi.copy()
        poi = pos[int(np.argmin(np.abs(t)))].copy()
        poi[2] = 0.0

    if real_rpy is not None:
        rpy = real_rpy.copy()
    else:
        acc = _gauss_lowpass(np.gradient(vel, DT, axis=0), 0.08)
        yaw = yaw_cmd + math.radians(1.0) * _steps(rng, t, fl.yaw_steps_deg, fl.yaw_step_every_s)
        if fl.yaw_osc_deg > 0:  # drawn only when used: presets without it keep their streams
            yaw = yaw + math.radians(fl.yaw_osc_deg) * np.sin(2 * np.pi * t / fl.yaw_osc_period_s + rng.uniform(0, 2 * np.pi))
        yaw = yaw + math.radians(fl.yaw_rate_dps) * (t - t[0])
        R_fly = _attitude_from_accel(acc, yaw)
        vib = math.radians(fl.vibration_deg)
        d_roll = vib * smooth_noise(rng, t, 1.0, 6.0, 14.0, 5) + math.radians(1.0) * _pulses(
            rng, t, fl.roll_steps_deg, fl.yaw_step_every_s
        )
        d_pitch = vib * smooth_noise(rng, t, 1.0, 6.0, 14.0, 5) + math.radians(0.6) * _pulses(
            rng, t, fl.roll_steps_deg, fl.yaw_step_every_s * 1.5
        )
        d_yaw = 0.5 * vib * smooth_noise(rng, t, 1.0, 4.0, 10.0, 4)
        R = R_fly @ euler_to_matrix(d_roll, d_pitch, d_yaw)
        r_, p_, y_ = matrix_to_euler(R)
        rpy = np.stack([r_, p_, np.unwrap(y_)], axis=1)
    R = euler_to_matrix(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    omega_b = _body_rates(R)

    gimbal_rpy = None
    if cfg.gimbal is not None:
        g = cfg.gimbal
        if g.yaw_mode == "poi":
            d = poi[None, :2] - pos[:, :2]
            gyaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        elif g.yaw_mode == "follow":
            gyaw = _first_order_lag(rpy[:, 2], 0.5)
        else:
            raise ValueError(f"unknown gimbal yaw_mode {g.yaw_mode!r}; valid: follow, poi")
        res = math.radians(g.residual_deg)
        gimbal_rpy = np.stack(
            [
                res * smooth_noise(rng, t, 1.0, 0.3, 2.0, 4),
                math.radians(g.pitch_deg) + res * smooth_noise(rng, t, 1.0, 0.3, 2.0, 4),
                gyaw + res * smooth_noise(rng, t, 1.0, 0.3, 2.0, 4),
            ],
            axis=1,
        )
    wobble = None
    if cfg.mount_wobble_deg > 0:  # drawn last and only when used: other presets keep their streams
        if cfg.gimbal is not None:
            raise ValueError("mount_wobble_deg applies to a fixed camera mount; this scenario has a gimbal")
        w = math.radians(cfg.mount_wobble_deg)
        wobble = np.stack([w * smooth_noise(rng, t, 1.0, WOBBLE_HZ[0], WOBBLE_HZ[1], 5) for _ in range(3)], axis=1)
    return Trajectory(t=t, pos=pos, vel=vel, rpy=rpy, omega=omega_b, gimbal_rpy=gimbal_rpy, poi=poi,
                      wobble_rpy=wobble)
