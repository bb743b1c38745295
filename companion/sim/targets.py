"""Ground targets with non-linear motion, simulated at the frames' exposure times.

State per target (arrays over targets, one loop over time): position (north, east) m on the
ground plane, heading ψ (rad, 0 = north, π/2 = east), speed v (m/s). Kinematics (unicycle)::

    n' = v cos ψ,   e' = v sin ψ,   ψ' = ω,   v' = clip(k_v (v_des - v), -a_brake, a_acc)

Turn rate ω by mode:
* road vehicles follow a lane line (point p, direction d, lateral offset o to the right):
  ψ_des = atan2(d) - atan(k_ct · e_ct), e_ct = signed offset error, ω = clip(k_ψ wrap(ψ_des - ψ),
  ±min(ω_max, a_lat / v)); behaviours: cruise with speed changes, stop-and-go, lane change, U-turn
  (direction flips to the opposite lane: the limited-rate controller turns the car around);
* free vehicles: piecewise constant-rate turns, straight runs, stop-and-go, U-turns (ω = ±π / T);
* pedestrians: wandering heading (Ornstein–Uhlenbeck turn rate, τ = 1.5 s), walking speed
  1.0–1.7 m/s, random stops.
Parked vehicles never move. New targets enter from just outside the view (Poisson, spawn_per_s),
heading into it; everything leaves the view on its own.

Sizes (length × width × height, m) by VisDrone category: pedestrian 1 (0.5 × 0.5 × 1.7),
car 4 (4.5 × 1.8 × 1.5), van 5 (5.2 × 2.0 × 2.2), truck 6 (8.5 × 2.5 × 3.3), bus 9 (12 × 2.6 × 3.2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.sim.config import TargetSpec
from companion.sim.scene import Layout

__all__ = ["CATEGORY_NAMES", "SIZES", "TargetSet", "simulate_targets", "box_corners"]

CATEGORY_NAMES = {1: "pedestrian", 4: "car", 5: "van", 6: "truck", 9: "bus"}
SIZES = {1: (0.5, 0.5, 1.7), 4: (4.5, 1.8, 1.5), 5: (5.2, 2.0, 2.2), 6: (8.5, 2.5, 3.3), 9: (12.0, 2.6, 3.2)}
COLORS = [(40, 40, 190), (215, 215, 215), (35, 35, 35), (170, 100, 40), (50, 170, 210), (130, 130, 130), (40, 120, 40), (200, 60, 160)]

K_V, A_ACC, A_BRAKE = 1.2, 2.5, 4.0
K_PSI, K_CT, OMEGA_MAX, A_LAT = 3.0, 0.35, math.radians(35), 3.5
PED_TAU, PED_SIGMA = 1.5, math.radians(40)


@dataclass
class TargetSet:
    """Simulated targets over F frames.

    ids (N,) int from 1; category (N,) VisDrone category; size (N, 3) l, w, h; color (N, 3) BGR;
    pos (F, N, 2) north/east; heading (F, N); speed (F, N); alive (F, N) bool.
    """

    ids: np.ndarray
    category: np.ndarray
    size: np.ndarray
    color: np.ndarray
    pos: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    alive: np.ndarray


def box_corners(pos: np.ndarray, heading: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(N, 8, 3) NED corners of ground cuboids: bottom 4 (down = 0) then top 4 (down = -h)."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw, h = size[:, 0] / 2, size[:, 1] / 2, size[:, 2]
    sl = np.array([1, 1, -1, -1], float)
    sw = np.array([1, -1, -1, 1], float)
    dn = sl[None] * hl[:, None] * c[:, None] - sw[None] * hw[:, None] * s[:, None]
    de = sl[None] * hl[:, None] * s[:, None] + sw[None] * hw[:, None] * c[:, None]
    n = pos[:, 0:1] + dn
    e = pos[:, 1:2] + de
    bottom = np.stack([n, e, np.zeros_like(n)], axis=2)
    top = np.stack([n, e, np.broadcast_to(-h[:, None], n.shape)], axis=2)
    return np.concatenate([bottom, top], axis=1)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class _Pop:
    """Growing arrays of target attributes and state."""

    def __init__(self):
        self.rows: list[dict] = []

    def add(self, **kw):
        self.rows.append(kw)
        return len(self.rows) - 1


def simulate_targets(
    spec: TargetSpec,
    layout: Layout,
    times: np.ndarray,
    sample_view: "callable",
    sample_entry: "callable",
    rng: np.random.Generator,
    substeps: int = 2,
) -> TargetSet:
    """Simulate targets at ``times`` (F,) (exposure times, s).

    sample_view(rng, frame_index) -> (north, east) a ground point inside that frame's view;
    sample_entry(rng, frame_index) -> ((north, east), inward heading) just outside the view.
    """
    F = len(times)
    roads = layout.roads
    rows: list[dict] = []

    def new_target(cat: int, p: np.ndarray, heading: float | None, born: int, parked: bool = False) -> None:
        vehicle = cat != 1
        row = dict(cat=cat, born=born, parked=parked, n=float(p[0]), e=float(p[1]))
        row["color"] = COLORS[int(rng.integers(len(COLORS)))] if vehicle else tuple(int(x) for x in rng.integers(30, 230, 3))
        row["size"] = np.array(SIZES[cat]) * rng.uniform(0.9, 1.1, 3)
        row["road"] = -1
        if vehicle and not parked and roads and rng.random() < spec.road_bias:
            dist = [abs((p - np.asarray(r.p0)) @ r.right()) for r in roads]
            k = int(np.argmin(dist))
            r = roads[k]
            sign = 1.0
            if heading is not None and (math.cos(heading) * r.d[0] + math.sin(heading) * r.d[1]) < 0:
                sign = -1.0
            elif heading is None and rng.random() < 0.5:
                sign = -1.0
            lane = int(rng.integers(r.lanes))
            off = (lane + 0.5) * r.lane_w
            # snap onto the lane: p = p0 + s d + sign·off·right
            s = (p - np.asarray(r.p0)) @ np.asarray(r.d)
            q = np.asarray(r.p0) + s * np.asarray(r.d) + sign * off * r.right()
            row.update(n=float(q[0]), e=float(q[1]), road=k, dirsign=sign, lane=lane)
            heading = math.atan2(sign * r.d[1], sign * r.d[0])
        if heading is None:
            heading = rng.uniform(-math.pi, math.pi)
        if parked:
            row["vcruise"] = 0.0
        elif vehicle:
            row["vcruise"] = spec.vehicle_speed_mps * rng.uniform(0.6, 1.3)
        else:
            row["vcruise"] = rng.uniform(1.0, 1.7)
        row.update(psi=heading, v=0.0 if parked else row["vcruise"] * rng.uniform(0.5, 1.0))
        row.update(vdes=row["vcruise"], omega_cmd=0.0, next_event=times[born] + rng.exponential(2.0), behaviour="cruise")
        rows.append(row)

    # initial population inside the first view
    counts = [(4, spec.n_car), (5, spec.n_van), (6, spec.n_truck), (9, spec.n_bus), (1, spec.n_pedestrian)]
    for cat, n in counts:
        for _ in range(n):
            parked = cat != 1 and rng.random() < spec.static_fraction
            p = np.asarray(sample_view(rng, 0))
            if parked and roads:
                r = roads[int(np.argmin([abs((p - np.asarray(x.p0)) @ x.right()) for x in roads]))]
                s = (p - np.asarray(r.p0)) @ np.asarray(r.d)
                side = rng.choice([-1.0, 1.0])
                p = np.asarray(r.p0) + s * np.asarray(r.d) + side * (r.half_width + 1.3) * r.right()
                new_target(cat, p, math.atan2(r.d[1], r.d[0]) + (0 if rng.random() < 0.5 else math.pi), 0, parked=True)
            else:
                new_target(cat, p, None, 0)
    # spawn schedule
    dt_frames = np.diff(times, prepend=times[0] - (times[1] - times[0] if F > 1 else 0.033))
    spawn = rng.poisson(spec.spawn_per_s * dt_frames)
    spawn[0] = 0
    cat_p = np.array([spec.n_car, spec.n_van, spec.n_truck, spec.n_bus, spec.n_pedestrian], float) + 0.5
    cat_p /= cat_p.sum()
    cats = np.array([4, 5, 6, 9, 1])

    out_pos, out_psi, out_v, out_alive = [], [], [], []
    for f in range(F):
        for _ in range(int(spawn[f])):
            p, hd = sample_entry(rng, f)
            new_target(int(rng.choice(cats, p=cat_p)), np.asarray(p), hd, f)
        if f > 0:
            dt = (times[f] - times[f - 1]) / substeps
            for _ in range(substeps):
                _step(rows, roads, times[f - 1], dt, rng, f)
        out_pos.append([(r["n"], r["e"]) for r in rows])
        out_psi.append([r["psi"] for r in rows])
        out_v.append([r["v"] for r in rows])
        out_alive.append(len(rows))
    N = len(rows)
    pos = np.full((F, N, 2), np.nan)
    heading = np.full((F, N), np.nan)
    speed = np.full((F, N), np.nan)
    alive = np.zeros((F, N), bool)
    for f in range(F):
        k = out_alive[f]
        pos[f, :k] = out_pos[f]
        heading[f, :k] = out_psi[f]
        speed[f, :k] = out_v[f]
        alive[f, :k] = True
    return TargetSet(
        ids=np.arange(1, N + 1),
        category=np.array([r["cat"] for r in rows], int),
        size=np.array([r["size"] for r in rows]).reshape(N, 3),
        color=np.array([r["color"] for r in rows], int).reshape(N, 3),
        pos=pos,
        heading=heading,
        speed=speed,
        alive=alive,
    )


def _new_behaviour(r: dict, roads, t: float, rng: np.random.Generator) -> None:
    vehicle = r["cat"] != 1
    if not vehicle:
        if rng.random() < 0.15:
            r.update(behaviour="stop", vdes=0.0, next_event=t + rng.uniform(1.0, 4.0))
        else:
            r.update(behaviour="walk", vdes=r["vcruise"] * rng.uniform(0.8, 1.2), next_event=t + rng.uniform(2.0, 6.0))
        return
    u = rng.random()
    on_road = r["road"] >= 0
    if u < 0.45:
        r.update(behaviour="cruise", vdes=r["vcruise"] * rng.uniform(0.6, 1.3), omega_cmd=0.0, next_event=t + rng.uniform(2.0, 5.0))
    elif u < 0.65:
        r.update(behaviour="stop", vdes=0.0, omega_cmd=0.0, next_event=t + rng.uniform(1.0, 3.5))
    elif u < 0.85:
        if on_road:
            road = roads[r["road"]]
            if road.lanes > 1:
                r["lane"] = 1 - r["lane"]
            r.update(behaviour="lane", vdes=r["vcruise"], next_event=t + rng.uniform(2.0, 4.0))
        else:
            rate = rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(8, 30))
            r.update(behaviour="turn", vdes=r["vcruise"] * 0.7, omega_cmd=rate, next_event=t + rng.uniform(2.0, 5.0))
    else:
        dur = rng.uniform(3.0, 5.0)
        if on_road:
            r["dirsign"] = -r["dirsign"]
            r.update(behaviour="uturn", vdes=4.0, next_event=t + dur + 2.0)
        else:
            r.update(behaviour="uturn", vdes=4.0, omega_cmd=rng.choice([-1.0, 1.0]) * math.pi / dur, next_event=t + dur)


def _step(rows: list[dict], roads, t: float, dt: float, rng: np.random.Generator, f: int) -> None:
    for r in rows:
        if r["parked"]:
            continue
        if t >= r["next_event"]:
            _new_behaviour(r, roads, t, rng)
        v = r["v"]
        psi = r["psi"]
        if r["cat"] == 1:
            # OU turn rate: ω' = -ω/τ + σ sqrt(2/τ) ξ
            r["omega_cmd"] += -r["omega_cmd"] / PED_TAU * dt + PED_SIGMA * math.sqrt(2 * dt / PED_TAU) * rng.normal()
            omega = r["omega_cmd"]
        elif r["road"] >= 0:
            road = roads[r["road"]]
            sg = r["dirsign"]
            dn, de = road.d[0] * sg, road.d[1] * sg
            off = (r["lane"] + 0.5) * road.lane_w * sg
            # lane line point: p0 + off·right(road), right(road) = (-d_e, d_n)
            tn, te = road.p0[0] - off * road.d[1], road.p0[1] + off * road.d[0]
            e_ct = (r["n"] - tn) * (-de) + (r["e"] - te) * dn
            psi_des = math.atan2(de, dn) - math.atan(K_CT * e_ct)
            lim = min(OMEGA_MAX, A_LAT / max(v, 0.5))
            omega = min(lim, max(-lim, K_PSI * ((psi_des - psi + math.pi) % (2 * math.pi) - math.pi)))
        else:
            omega = r["omega_cmd"] if v > 0.3 else 0.0
        a = min(A_ACC, max(-A_BRAKE, K_V * (r["vdes"] - v)))
        v = max(0.0, v + a * dt)
        psi = psi + omega * dt
        r["n"] += v * math.cos(psi) * dt
        r["e"] += v * math.sin(psi) * dt
        r["v"] = v
        r["psi"] = (psi + math.pi) % (2 * math.pi) - math.pi
