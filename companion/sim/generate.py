"""``generate(config, out_dir) -> Recording``: one time-aligned recording folder.

Pipeline (all random draws from ``np.random.default_rng`` streams spawned from the seed):

1. frame stamps τ_i = (i-1)/fps + jitter (frames.csv: unix_start + τ_i); exposure τ_i - delay;
2. the true vehicle/gimbal motion over [τ_1 - delay - lead, τ_N + tail] (:mod:`.flight`);
3. camera pose at each exposure: c = p(τ_e), R_ned_cam = R_ned_body(τ_e) R_body_cam, or the
   gimbal's earth-frame attitude R(q_earth(τ_e)) C0;
4. the scene over the union of the camera footprints (:mod:`.scene`), targets (:mod:`.targets`);
5. per-frame ground truth (:mod:`.visibility`), detections (:mod:`.detector`);
6. the tlog (:mod:`.tlog`) with the scripted GCS commands, the video (:mod:`.renderer`,
   :mod:`.video`), the text files (:mod:`.writers`), camera.yaml and meta.json.

camera.yaml carries intrinsics and mount only (no ``latency_s``): the true capture delay is in
meta.json ``capture_delay_s`` so that its estimation can be tested.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.sim.config import GcsCommand, ScenarioConfig, VisDroneDetector
from companion.sim.detector import simulate_detections
from companion.sim.flight import Trajectory, build_trajectory
from companion.sim.reallog import read_attitude_log
from companion.sim.scene import Layout, build_layout, render_texture
from companion.sim.targets import CATEGORY_NAMES, TargetSet, box_corners, simulate_targets
from companion.sim.visibility import FrameTruth, annotate_frame, project_region
from companion.sim import writers
from dmtrack.splits import GENERATOR, split_of
from dmtrack.geometry.camera import C0, CameraModel, project_with_depth, save_camera_yaml
from dmtrack.geometry.rotations import quat_to_matrix

log = logging.getLogger(__name__)

__all__ = ["Recording", "Scenario", "generate", "generate_trajectories", "build_scenario", "exposure_motion_px", "COMMAND_IDS"]

COMMAND_IDS = {"track_point": 2004, "track_rect": 2005, "stop": 2010, "select": 31010}
MAX_RANGE_M = 350.0


@dataclass(frozen=True)
class Recording:
    """Paths of one generated sequence (video None in --no-video mode) and summary stats."""

    root: Path
    video: Path | None
    tlog: Path
    frames_csv: Path
    camera_yaml: Path
    gt: Path
    gt_visdrone: Path
    det: Path
    gt_world: Path
    gt_boxes3d: Path
    meta: Path
    stats: dict


@dataclass
class Scenario:
    """Everything simulated before writing: times, motion, camera poses, scene, targets, truth."""

    cfg: ScenarioConfig
    camera: CameraModel
    stamps: np.ndarray  # (F,) sim seconds, frame stamps
    exposure: np.ndarray  # (F,) sim seconds
    t0: float
    t1: float
    traj: Trajectory
    cam_pos: np.ndarray  # (F, 3)
    cam_R: np.ndarray  # (F, 3, 3) R_ned_cam
    layout: Layout
    targets: TargetSet
    truth: list  # FrameTruth per frame
    ignored: list  # per frame list of xyxy
    rngs: dict


def rng_streams(cfg: ScenarioConfig) -> dict[str, np.random.Generator]:
    """Independent generators per concern, from (seed, preset) — stable across runs and machines."""
    names = ["time", "flight", "scene", "targets", "detector", "telemetry", "render", "texture"]
    ss = np.random.SeedSequence([int(cfg.seed), zlib.crc32(cfg.preset.encode())])
    return {n: np.random.default_rng(s) for n, s in zip(names, ss.spawn(len(names)))}


def make_camera(cfg: ScenarioConfig) -> CameraModel:
    return CameraModel.from_fov(cfg.width, cfg.height, cfg.hfov_deg).with_mount(
        cfg.mount_roll_deg, cfg.mount_pitch_deg, cfg.mount_yaw_deg
    )


def camera_poses(cfg: ScenarioConfig, camera: CameraModel, traj: Trajectory, times: np.ndarray):
    """True camera centre (N, 3) and R_ned_cam (N, 3, 3) at sim times (camera at the vehicle's
    position; a gimbal holds its earth-frame attitude; a soft fixed mount adds its wobble, which the
    telemetry never sees)."""
    pos = traj.position(times)
    if cfg.gimbal is not None:
        R = quat_to_matrix(traj.gimbal_quat_earth(times)) @ C0
    else:
        R = traj.R_ned_body(times) @ traj.R_body_mount(times) @ camera.R_body_cam
    return pos, R


def _ground_points(camera: CameraModel, pos, R, pixels) -> np.ndarray:
    """Ground hits of pixel rays (N, 2) NE; rays that miss or go far are cut at MAX_RANGE_M."""
    rays = camera.pixel_ray(pixels, R)
    out = []
    for r in rays:
        if r[2] > 1e-6:
            s = -pos[2] / r[2]
            p = pos[:2] + s * r[:2]
            if np.linalg.norm(p - pos[:2]) <= MAX_RANGE_M:
                out.append(p)
                continue
        h = r[:2] / max(np.linalg.norm(r[:2]), 1e-9)
        out.append(pos[:2] + MAX_RANGE_M * h)
    return np.asarray(out)


def build_scenario(cfg: ScenarioConfig, with_texture: bool = True) -> tuple[Scenario, object]:
    """Simulate everything but the files. Returns (scenario, texture or None)."""
    rngs = rng_streams(cfg)
    F = int(cfg.frames)
    if F < 2:
        raise ValueError("frames must be >= 2")
    if not 0.0 <= cfg.capture_delay_s <= 0.5:
        raise ValueError(f"capture_delay_s must be in [0, 0.5] s, got {cfg.capture_delay_s}")
    stamps = np.arange(F) / cfg.fps
    if cfg.frame_jitter_s > 0:
        stamps = stamps + np.clip(rngs["time"].normal(0, cfg.frame_jitter_s, F), -0.3 / cfg.fps, 0.3 / cfg.fps)
        stamps[0] = 0.0
    exposure = stamps - cfg.capture_delay_s
    t0 = exposure[0] - cfg.telemetry_lead_s
    t1 = stamps[-1] + cfg.telemetry_tail_s
    real = read_attitude_log(cfg.attitude_from) if cfg.attitude_from else None
    traj = build_trajectory(cfg, t0, t1, rngs["flight"], real)
    camera = make_camera(cfg)
    cam_pos, cam_R = camera_poses(cfg, camera, traj, exposure)

    W, H = cfg.width, cfg.height
    border = np.array([[0, 0], [W / 2, 0], [W, 0], [W, H / 2], [W, H], [W / 2, H], [0, H], [0, H / 2], [W / 2, H / 2]], float)
    foot = []
    centres = []
    for f in range(0, F, max(1, F // 30)):
        g = _ground_points(camera, cam_pos[f], cam_R[f], border)
        foot.append(g)
        centres.append(g[-1])
    foot = np.concatenate(foot + [traj.position(exposure[[0, -1]])[:, :2]])
    margin = 80.0
    region = (foot[:, 0].min() - margin, foot[:, 0].max() + margin, foot[:, 1].min() - margin, foot[:, 1].max() + margin)
    highway = math.radians(cfg.flight.heading_deg) if cfg.flight.kind == "highway" else None
    layout = build_layout(region, rngs["scene"], highway, np.asarray(centres))

    def sample_view(rng, f):
        for _ in range(60):
            uv = np.array([[rng.uniform(0, W), rng.uniform(0.08 * H, H)]])
            p = camera.intersect_ground(uv, cam_pos[f], cam_R[f])[0]
            if np.all(np.isfinite(p)) and np.linalg.norm(p[:2] - cam_pos[f, :2]) < 0.8 * MAX_RANGE_M:
                return p[:2]
        return cam_pos[f, :2] + rng.normal(0, 10, 2)

    def sample_entry(rng, f):
        side = rng.integers(4)
        t = rng.uniform(0.1, 0.9)
        uv = [[-0.12 * W, t * H], [1.12 * W, t * H], [t * W, -0.12 * H], [t * W, 1.12 * H]][int(side)]
        p = _ground_points(camera, cam_pos[f], cam_R[f], np.array([uv, [W / 2, H / 2]]))
        d = p[1] - p[0]
        hd = math.atan2(d[1], d[0]) + rng.normal(0, 0.5)
        return p[0], hd

    targets = simulate_targets(cfg.targets, layout, exposure, sample_view, sample_entry, rngs["targets"])
    truth, ignored = [], []
    K = camera.K
    for f in range(F):
        idx = np.flatnonzero(targets.alive[f])
        corners = box_corners(targets.pos[f, idx], targets.heading[f, idx], targets.size[idx])
        truth.append(annotate_frame(corners, idx, K, cam_pos[f], cam_R[f], W, H))
        ig = []
        for poly in layout.parking:
            b = project_region(poly, K, cam_pos[f], cam_R[f], W, H)
            if b is not None:
                ig.append(b)
        ignored.append(ig)
    texture = (render_texture(layout, cfg.render.texture_m_per_px, rngs["texture"], contrast=cfg.render.texture_contrast)
               if with_texture else None)
    sc = Scenario(cfg, camera, stamps, exposure, t0, t1, traj, cam_pos, cam_R, layout, targets, truth, ignored, rngs)
    return sc, texture


CLUTTER_M2_PER_SITE = 250.0  # one random ground-clutter site per this many m² of the scene


def ground_clutter(sc: Scenario, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Fixed ground objects a detector mistakes for targets (visdrone model): the scene's trees
    (size = crown diameter) and random sites (one per CLUTTER_M2_PER_SITE m², log-normal size
    around 2 m, aspect ratio log-normal σ 0.3), projected into every frame. Returns per frame
    (site ids (K,), xyxy (K, 4)) of the sites whose box centre is in the image."""
    n0, n1, e0, e1 = sc.layout.region
    n_rand = int((n1 - n0) * (e1 - e0) / CLUTTER_M2_PER_SITE)
    trees = np.asarray(sc.layout.trees, float).reshape(-1, 3)
    ne = np.concatenate([trees[:, :2], np.column_stack([rng.uniform(n0, n1, n_rand), rng.uniform(e0, e1, n_rand)])])
    size = np.concatenate([np.clip(2 * trees[:, 2], 1.5, 6.0), np.exp(rng.normal(math.log(2.0), 0.4, n_rand))])
    ar = np.exp(rng.normal(0, 0.3, len(ne)))
    pts = np.column_stack([ne, np.zeros(len(ne))])
    fx = sc.camera.K[0, 0]
    W, H = sc.cfg.width, sc.cfg.height
    out = []
    for f in range(sc.cfg.frames):
        uv, z = project_with_depth(sc.camera.K, pts, sc.cam_pos[f], sc.cam_R[f])
        ok = (z > 1.0) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        idx = np.flatnonzero(ok)
        px = size[idx] * fx / z[idx]
        hw, hh = px * np.sqrt(ar[idx]) / 2, px / np.sqrt(ar[idx]) / 2
        c = uv[idx]
        out.append((idx, np.column_stack([c[:, 0] - hw, c[:, 1] - hh, c[:, 0] + hw, c[:, 1] + hh])))
    return out


def _resolve_commands(sc: Scenario) -> list[dict]:
    """GCS commands → COMMAND_LONG parameters from the gt box of the named target at that frame."""
    cfg = sc.cfg
    out = []
    for c in cfg.commands:
        if c.kind not in COMMAND_IDS:
            raise ValueError(f"unknown command kind {c.kind!r}; valid: {', '.join(COMMAND_IDS)}")
        if not 1 <= c.frame <= cfg.frames:
            raise ValueError(f"command frame {c.frame} outside 1..{cfg.frames}")
        params = [0.0] * 7
        box = None
        if c.kind in ("track_point", "track_rect"):
            tr = sc.truth[c.frame - 1]
            ids = sc.targets.ids[tr.index]
            hit = np.flatnonzero(ids == c.target_id)
            if len(hit) == 0:
                visible = ", ".join(str(i) for i in ids[:30])
                raise ValueError(f"target {c.target_id} is not visible at frame {c.frame}; visible ids: {visible}")
            box = tr.box[hit[0]]
            W, H = cfg.width, cfg.height
            if c.kind == "track_point":
                params[0] = (box[0] + box[2]) / 2 / W
                params[1] = (box[1] + box[3]) / 2 / H
                params[2] = max(box[2] - box[0], box[3] - box[1]) / 2 / W
            else:
                params[:4] = [box[0] / W, box[1] / H, box[2] / W, box[3] / H]
        elif c.kind == "select":
            if c.target_id is None:
                raise ValueError("select needs a target id")
            params[0] = float(c.target_id)
        out.append({
            "frame": c.frame, "kind": c.kind, "command": COMMAND_IDS[c.kind], "target_id": c.target_id,
            "params": [float(p) for p in params], "unix_time": float(cfg.unix_start + sc.stamps[c.frame - 1]),
            "gt_box_xyxy": None if box is None else [float(x) for x in box],
        })
    return out


def _write_text_outputs(sc: Scenario, root: Path) -> dict:
    cfg = sc.cfg
    T = sc.targets
    (root / "gt").mkdir(parents=True, exist_ok=True)
    writers.write_frames_csv(root / "frames.csv", cfg.unix_start + sc.stamps)
    writers.write_seqinfo(root / "seqinfo.ini", root.name, cfg.fps, cfg.frames, cfg.width, cfg.height)
    gt_rows, vd_rows, world_rows, b3_rows, ig_rows = [], [], [], [], []
    for f, tr in enumerate(sc.truth):
        fr = f + 1
        order = np.argsort(T.ids[tr.index])
        for k in order:
            i = tr.index[k]
            tid = int(T.ids[i])
            gt_rows.append((fr, tid, tr.box[k], float(tr.visibility[k])))
            vd_rows.append((fr, tid, tr.box[k], int(T.category[i]), float(tr.truncation[k]), float(tr.occlusion[k])))
            n, e = T.pos[f, i]
            world_rows.append((fr, tid, n, e, 0.0))
            b3_rows.append((fr, tid, int(T.category[i]), n, e, 0.0, float(T.heading[f, i]), *map(float, T.size[i])))
        for b in sc.ignored[f]:
            ig_rows.append((fr, b))
    writers.write_gt(root / "gt" / "gt.txt", gt_rows)
    writers.write_visdrone(root / "gt_visdrone.txt", vd_rows, ig_rows)
    writers.write_gt_world(root / "gt_world.csv", world_rows)
    writers.write_boxes3d(root / "gt_boxes3d.csv", b3_rows)
    ids_of = [T.ids[tr.index] for tr in sc.truth]
    clutter = None
    if isinstance(cfg.detector, VisDroneDetector) and cfg.detector.enabled:
        clutter = ground_clutter(sc, sc.rngs["detector"])
    det, dstats = simulate_detections(sc.truth, ids_of, cfg.detector, cfg.width, cfg.height, sc.rngs["detector"],
                                      clutter)
    writers.write_det(root / "det.txt", det)
    sizes = np.array([math.sqrt(max((b[2] - b[0]) * (b[3] - b[1]), 0)) for _, _, b, _ in gt_rows]) if gt_rows else np.zeros(0)
    per_frame = np.array([len(tr.index) for tr in sc.truth])
    cats = {}
    for _, _, _, c, _, _ in vd_rows:
        cats[CATEGORY_NAMES[c]] = cats.get(CATEGORY_NAMES[c], 0) + 1
    stats = {
        "gt_rows": len(gt_rows),
        "ids": int(len(np.unique([r[1] for r in gt_rows]))) if gt_rows else 0,
        "targets_simulated": int(len(T.ids)),
        "objects_per_frame": {"mean": float(per_frame.mean()), "min": int(per_frame.min()), "max": int(per_frame.max())},
        "box_size_px": {q: float(np.percentile(sizes, p)) if len(sizes) else 0.0
                        for q, p in (("p10", 10), ("p50", 50), ("p90", 90))},
        "box_size_hist": {"<8": int(np.sum(sizes < 8)), "8-16": int(np.sum((sizes >= 8) & (sizes < 16))),
                          "16-32": int(np.sum((sizes >= 16) & (sizes < 32))), "32-64": int(np.sum((sizes >= 32) & (sizes < 64))),
                          ">=64": int(np.sum(sizes >= 64))},
        "categories": cats,
        "ignored_region_rows": len(ig_rows),
        "det_rows": int(len(det)),
        "detector": dstats,
        "missed_share": dstats["missed"] / max(dstats["gt"], 1),
        "low_score_share_of_true": dstats["low_score_true"] / max(dstats["true_det"], 1),
        "false_pos_share": dstats["false_pos"] / max(len(det), 1),
    }
    return stats


def _write_tlog(sc: Scenario, root: Path, commands: list[dict]) -> dict:
    from companion.sim import tlog as tl

    cfg = sc.cfg
    rng = sc.rngs["telemetry"]
    w = tl.TlogWriter(rng, cfg.telemetry.link_latency_s, cfg.telemetry.link_jitter_s, cfg.unix_start)
    facts = tl.write_vehicle_telemetry(cfg, sc.traj, sc.t0, sc.t1, w, rng)
    enc = w.encoder(tl.GCS)
    for c in commands:
        st = sc.stamps[c["frame"] - 1]
        msg = enc.command_long_encode(tl.COMPANION[0], tl.COMPANION[1], c["command"], 0, *c["params"])
        w.send(tl.GCS, msg, st)
    w.write(root / "flight.tlog")
    facts["message_counts"] = dict(sorted(w.counts.items()))
    return facts


def exposure_motion_px(sc: Scenario, f: int) -> np.ndarray | None:
    """Image motion (2,) px of the ground point at the image centre during frame ``f``'s exposure
    (from exposure − exposure_s/2 to + exposure_s/2): the motion-blur length and direction the
    renderer applies; None where the centre ray misses the ground (sky)."""
    cfg = sc.cfg
    half = cfg.render.exposure_s / 2
    p, R = camera_poses(cfg, sc.camera, sc.traj, np.array([sc.exposure[f] - half, sc.exposure[f] + half]))
    centre = sc.camera.intersect_ground([[cfg.width / 2, cfg.height / 2]], sc.cam_pos[f], sc.cam_R[f])
    if not np.all(np.isfinite(centre)):
        return None
    return sc.camera.project(centre, p[1], R[1])[0] - sc.camera.project(centre, p[0], R[0])[0]


def _render_video(sc: Scenario, texture, root: Path, progress=None) -> dict:
    from companion.sim.renderer import Renderer
    from companion.sim.video import VideoWriter

    cfg = sc.cfg
    T = sc.targets
    r = Renderer(texture, sc.camera.K, cfg.width, cfg.height, sc.rngs["render"], cfg.render.sensor_noise)
    t_start = time.perf_counter()
    with VideoWriter(root / "video.mp4", cfg.width, cfg.height, cfg.fps, cfg.render.crf, cfg.render.x264_preset) as vw:
        for f in range(cfg.frames):
            idx = np.flatnonzero(T.alive[f])
            corners = box_corners(T.pos[f, idx], T.heading[f, idx], T.size[idx])
            motion = exposure_motion_px(sc, f) if cfg.render.motion_blur else None
            img = r.render(sc.cam_pos[f], sc.cam_R[f], corners, T.color[idx], f, motion)
            vw.write(img, sc.stamps[f])
            if progress is not None:
                progress.update(1)
    dt = time.perf_counter() - t_start
    return {"render_encode_fps": cfg.frames / dt if dt > 0 else float("inf")}


def split_name(seed: int) -> str | None:
    """The seed's split (dmtrack.splits), None for a seed in no split."""
    try:
        return split_of(seed)
    except ValueError:
        return None


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def generate(cfg: ScenarioConfig, out_dir: str | Path, progress=None) -> Recording:
    """Write one recording folder (see the module docstring and :mod:`.writers` for the files).

    progress: optional object with ``update(n)`` (e.g. a tqdm bar over frames).
    """
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    sc, texture = build_scenario(cfg, with_texture=cfg.video)
    commands = _resolve_commands(sc)
    stats = _write_text_outputs(sc, root)
    facts = _write_tlog(sc, root, commands)
    extra = {"gimbal": {"sysid": 1, "compid": 154, "flags": cfg.gimbal.flags}} if cfg.gimbal else None
    save_camera_yaml(sc.camera, root / "camera.yaml", extra=extra)
    video = None
    if cfg.video:
        stats.update(_render_video(sc, texture, root, progress))
        video = root / "video.mp4"
    elif progress is not None:
        progress.update(cfg.frames)
    meta = {
        "generator": GENERATOR,
        "preset": cfg.preset,
        "seed": cfg.seed,
        "frames": cfg.frames,
        "fps": cfg.fps,
        "split": split_name(cfg.seed),
        "width": cfg.width,
        "height": cfg.height,
        "capture_delay_s": cfg.capture_delay_s,
        "detector_model": cfg.detector.model,
        "unix_start": cfg.unix_start,
        "boot_unix": facts["boot_unix"],
        "telemetry_start_unix": cfg.unix_start + sc.t0,
        "telemetry_end_unix": cfg.unix_start + sc.t1,
        "home": {"lat": cfg.home_lat, "lon": cfg.home_lon, "alt": cfg.home_alt},
        "gimbal": None if cfg.gimbal is None else dataclasses.asdict(cfg.gimbal),
        "attitude_from": cfg.attitude_from,
        "noise": {
            "telemetry": dataclasses.asdict(cfg.telemetry),
            "detector": dataclasses.asdict(cfg.detector),
            "render": dataclasses.asdict(cfg.render),
            "frame_jitter_s": cfg.frame_jitter_s,
        },
        "rates_hz": {"ATTITUDE": cfg.attitude_rate_hz, "LOCAL_POSITION_NED": cfg.position_rate_hz,
                     "GLOBAL_POSITION_INT": cfg.position_rate_hz, "HEARTBEAT": 1.0, "SYSTEM_TIME": 1.0,
                     "GIMBAL_DEVICE_ATTITUDE_STATUS": cfg.gimbal.rate_hz if cfg.gimbal else 0.0},
        "ids": {"vehicle": [1, 1], "gimbal": [1, 154], "gcs": [255, 190], "companion_target": [1, 100]},
        "commands": commands,
        "landmarks_ned": [[n, e, 0.0] for n, e in sc.layout.gcps],
        "counts": stats,
        "tlog_messages": facts["message_counts"],
        "command": cfg.command_line,
        "config": dataclasses.asdict(cfg),
    }
    (root / "meta.json").write_text(json.dumps(meta, indent=2, default=_json_default))
    log.info("wrote %s: %d frames, %d gt rows, %d det rows", root, cfg.frames, stats["gt_rows"], stats["det_rows"])
    return Recording(
        root=root, video=video, tlog=root / "flight.tlog", frames_csv=root / "frames.csv",
        camera_yaml=root / "camera.yaml", gt=root / "gt" / "gt.txt", gt_visdrone=root / "gt_visdrone.txt",
        det=root / "det.txt", gt_world=root / "gt_world.csv", gt_boxes3d=root / "gt_boxes3d.csv",
        meta=root / "meta.json", stats=stats,
    )


def generate_trajectories(cfg: ScenarioConfig, out_dir: str | Path, n_sequences: int, progress=None) -> list[Path]:
    """Trajectories-only mode: ``n_sequences`` short sequences (seeds seed, seed+1, …), each
    ``<out>/<preset>_<seed>/gt/gt.txt`` (MOT17) and a small ``meta.json`` (generator, preset, seed,
    frames: what :mod:`dmtrack.splits` reads), no texture, video, tlog or detections."""
    out = []
    root = Path(out_dir)
    for k in range(int(n_sequences)):
        c = dataclasses.replace(cfg, seed=cfg.seed + k, video=False)
        sc, _ = build_scenario(c, with_texture=False)
        d = root / f"{c.preset}_{c.seed:06d}" / "gt"
        d.mkdir(parents=True, exist_ok=True)
        rows = []
        for f, tr in enumerate(sc.truth):
            for k2 in np.argsort(sc.targets.ids[tr.index]):
                rows.append((f + 1, int(sc.targets.ids[tr.index[k2]]), tr.box[k2], float(tr.visibility[k2])))
        writers.write_gt(d / "gt.txt", rows)
        meta = {"generator": GENERATOR, "mode": "trajectories", "preset": c.preset, "seed": c.seed,
                "frames": c.frames, "fps": c.fps, "command": c.command_line}
        (d.parent / "meta.json").write_text(json.dumps(meta, indent=2))
        out.append(d / "gt.txt")
        if progress is not None:
            progress.update(1)
    return out


def parse_command(text: str) -> GcsCommand:
    """``FRAME:track_point:ID`` | ``FRAME:track_rect:ID`` | ``FRAME:select:ID`` | ``FRAME:stop``."""
    parts = text.split(":")
    try:
        frame = int(parts[0])
    except (ValueError, IndexError):
        raise ValueError(f"bad command {text!r}: expected FRAME:KIND[:ID]") from None
    kind = parts[1] if len(parts) > 1 else ""
    if kind not in COMMAND_IDS:
        raise ValueError(f"bad command {text!r}: kind must be one of {', '.join(COMMAND_IDS)}")
    tid = None
    if kind != "stop":
        if len(parts) != 3:
            raise ValueError(f"bad command {text!r}: {kind} needs a target id (FRAME:{kind}:ID)")
        tid = int(parts[2])
    elif len(parts) != 2:
        raise ValueError(f"bad command {text!r}: stop takes no id")
    return GcsCommand(frame=frame, kind=kind, target_id=tid)
