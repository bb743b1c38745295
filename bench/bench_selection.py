"""The selected target on unseen recordings: ACTIVE with IoU ≥ 0.5 on each selection window.

    python bench/bench_selection.py                          # seeds 2000-2005 (test split), replay
    python bench/bench_selection.py --seeds 2000-2011 --live # also played live over UDP
    python bench/bench_selection.py --seeds 1000-1040 --target-only --target switch_gate=0.5
                                     # the Target alone on the inputs the replays saved (tune sweeps)

Per seed (test split 2000-2999, never used for tuning): the generator (``python -m
companion.sim.cli``, preset cycling orbit / hover / oblique, 300 frames 640x360) makes the
recording twice: first without video to pick the ground station's targets from the ground truth
(seeded: a gt object visible ≥ 0.8 and ≥ 20 px at the selecting frame, present in ≥ 80 % of the
next 120 frames), then with video and the commands ``30:track_point:A``, ``150:track_rect:B``
(a switch, no STOP between) and ``280:stop``. The companion replays it (``--mav flight.tlog``,
``dets:`` its det.txt, ``--status-hz 30``) and, with ``--live``, plays it live: the test process
re-sends the tlog over UDP in real time (commands included) while the video is paced like a
camera. :mod:`companion.sim.selection_score` scores target.csv per selection window.

Targets (issue 13): replay ≥ 95 % of each window's visible frames ACTIVE (no COASTING) with IoU
≥ 0.5, gaps ≤ 2 s COASTING and ACTIVE again ≤ 0.5 s after the target is detected again; live ≥ 80 %.
Recordings are cached under bench/out/selection/.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "out" / "selection"
PRESETS = ("orbit", "hover", "oblique")
sys.path.insert(0, str(ROOT))


def sim(args: list[str]) -> None:
    subprocess.run([sys.executable, "-m", "companion.sim.cli", *args], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def pick_targets(truth: Path, seed: int, frames=(30, 150), span: int = 120) -> list[int]:
    from dmtrack.formats.mot import read_mot_results

    gt = read_mot_results(truth / "gt" / "gt.txt")
    vis = gt.extra["visibility"]
    rng = np.random.default_rng(seed)
    chosen = []
    for f in frames:
        here = gt.frame == f
        size = np.sqrt((gt.xyxy[:, 2] - gt.xyxy[:, 0]) * (gt.xyxy[:, 3] - gt.xyxy[:, 1]))
        ok = []
        for i in np.flatnonzero(here & (vis >= 0.8) & (size >= 20)):
            gid = gt.id[i]
            present = np.sum((gt.id == gid) & (gt.frame > f) & (gt.frame <= f + span))
            if present >= 0.8 * span and gid not in chosen:
                ok.append(int(gid))
        if not ok:
            raise RuntimeError(f"seed {seed}: no target to select at frame {f}")
        chosen.append(int(rng.choice(sorted(ok))))
    return chosen


def make_recording(seed: int, frames: int = 300) -> Path:
    preset = PRESETS[seed % len(PRESETS)]
    rec = OUT / f"{preset}_{seed}"
    if (rec / "meta.json").exists():
        return rec
    truth = OUT / f"truth_{seed}"
    common = ["--preset", preset, "--seed", str(seed), "--frames", str(frames), "--width", "640", "--height", "360"]
    sim([*common, "--no-video", "--out", str(truth)])
    a, b = pick_targets(truth, seed)
    sim([*common, "--crf", "32", "--command", f"30:track_point:{a}", "--command", f"150:track_rect:{b}",
         "--command", "280:stop", "--out", str(rec)])
    return rec


def replay(rec: Path, out: Path, target: dict | None = None) -> None:
    """``target``: TargetConfig fields to override (``--target``, for choosing them on tune seeds).
    The Target's inputs (every select / update / release, in order) are saved to
    ``out/target_inputs.pkl`` for :func:`replay_target` (``--target-only``)."""
    from dataclasses import replace as dc_replace

    from companion.app import AppConfig, Companion
    from companion.app_cli import open_pipeline

    cfg = AppConfig(video=str(rec / "video.mp4"), frame_times=str(rec / "frames.csv"), mav=str(rec / "flight.tlog"),
                    camera=str(rec / "camera.yaml"), detector=f"dets:{rec / 'det.txt'}", out=str(out),
                    annotate=False, status_hz=30.0)
    camera, source, detector, link = open_pipeline(cfg)
    try:
        companion = Companion(cfg, camera, source, detector, link)
        config = dc_replace(companion.target.config, **(target or {}))
        companion.target = _RecordingTarget(companion, config, fps=companion.target._fps)
        companion.run()
        with open(out / "target_inputs.pkl", "wb") as f:
            pickle.dump({"fps": companion.target._fps, "camera": companion.pipeline.camera,
                         "app_target": {k: getattr(cfg.target_config(), k)   # what AppConfig sets
                                        for k in ("coast_timeout_s", "lost_timeout_s", "max_target_speed_m_s")},
                         "distorted": companion.pipeline._distorted, "calls": companion.target.calls}, f)
    finally:
        link.close()
        source.close()


def _target_class():
    from companion.target import Target

    return Target


class _RecordingTarget:
    """A Target that also records its inputs (the tracker's output, the pose of each frame as the
    arguments of its ``locate``, the boxes in the displayed image) so that the Target alone can be
    replayed on them (:func:`replay_target`) — a threshold sweep then costs no tracker runs."""

    def __new__(cls, companion, config, fps):
        base = _target_class()

        class Recording(base):
            def __init__(self):
                super().__init__(config, fps=fps)
                self.calls, self._inside = [], False

            def select(self, event, tracks, display, image_size, now=None, recent=()):
                self.calls.append(("select", (event, list(tracks), [np.asarray(b) for b in display], image_size, now,
                                              list(recent))))
                return super().select(event, tracks, display, image_size, now, recent)

            def release(self, reason="stopped by the operator"):
                if not self._inside:
                    self.calls.append(("release", (reason,)))
                return super().release(reason)

            def update(self, tracked, lost, now, *, camera_motion=None, locate=None):
                r = companion._result
                geo = None
                if locate is not None:   # FramePipeline.locate's closure: this frame's pose
                    cells = dict(zip(locate.__code__.co_freevars, (c.cell_contents for c in locate.__closure__)))
                    geo = (cells["position"], cells["R"], cells["pose"].height_agl)
                self.calls.append(("update", (list(tracked), list(lost), now, camera_motion, geo,
                                              dict(r.display), companion._frame_index)))
                self._inside = True
                try:
                    return super().update(tracked, lost, now, camera_motion=camera_motion, locate=locate)
                finally:
                    self._inside = False

        return Recording()


def _locator(geolocate_box, camera, position, R, height):
    def locate(xyxy, pixel_sigma=1.0):
        return geolocate_box(camera, xyxy, position, R, height, pixel_sigma=pixel_sigma)
    return locate


def replay_target(src: Path, out: Path, target: dict | None = None) -> dict:
    """The Target alone (this code, ``target`` overrides) on the inputs a replay saved
    (``src/target_inputs.pkl``): writes ``out/target.csv`` and ``out/summary.json`` (its
    re-acquisitions) as the full replay would — the same figures when nothing changed."""
    from dataclasses import replace as dc_replace

    from companion.outputs.target_log import TargetLog
    from companion.reports import target_box
    from companion.target import TargetConfig
    from dmtrack.geometry.geolocate import geolocate_box

    data = pickle.loads((src / "target_inputs.pkl").read_bytes())
    camera = data["camera"]
    config = dc_replace(TargetConfig(), **{**data.get("app_target", {}), **(target or {})})
    tgt = _target_class()(config, fps=data["fps"])

    def display_box(xyxy):
        if not data["distorted"]:
            return np.asarray(xyxy, float)
        from companion.detectors.undistort import distort_boxes

        return distort_boxes(np.asarray(xyxy, float), camera)[0]

    out.mkdir(parents=True, exist_ok=True)
    log = TargetLog(out / "target.csv")
    frames, events = {}, []
    for kind, args in data["calls"]:
        if kind == "select":
            recent = args[5] if len(args) > 5 else ()     # inputs saved before click_history_s: none
            events.append({"event": args[0].kind, "selected": tgt.select(*args[:4], now=args[4], recent=recent)})
        elif kind == "release":
            tgt.release(*args)
        else:
            tracked, lost, now, H, geo, display, frame = args
            status = tgt.update(tracked, lost, now, camera_motion=H,
                                locate=None if geo is None else _locator(geolocate_box, camera, *geo))
            t = status.track
            log.write(frame, now, status.state.value, None if t is None else t.track_id,
                      target_box(status, SimpleNamespace(display=display), display_box), status.reacquired)
            frames[frame] = True
    log.close()
    summary = {"reacquisitions": tgt.reacquisitions, "frames": len(frames), "selection_events": events}
    (out / "summary.json").write_text(json.dumps(summary))
    return summary


def live(rec: Path, out: Path) -> None:
    """The companion on UDP; this process re-sends the tlog (commands included) in real time from
    the companion's first processed frame on (sitl_tests/test_companion_live.py's Autopilot)."""
    sys.path.insert(0, str(ROOT / "sitl_tests"))
    sys.path.insert(0, str(ROOT / "tests"))
    from net_helpers import free_port
    from test_companion_live import FIRST_FRAME_IN_TLOG_S, READY_S, Autopilot, read_tlog

    port = free_port()
    ap = Autopilot(read_tlog(rec / "flight.tlog"), ("127.0.0.1", port))
    cmd = [sys.executable, "-m", "companion.app_cli", "--mav", f"udp:127.0.0.1:{port}", "--video", str(rec / "video.mp4"),
           "--camera", str(rec / "camera.yaml"), "--detector", f"dets:{rec / 'det.txt'}", "--no-annotate",
           "--status-hz", "30", "--out", str(out)]
    out.mkdir(parents=True, exist_ok=True)
    logf = open(out / "companion.log", "w")
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=logf, stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT), MAVLINK20="1"))
    try:
        if not ap.wait_ready(3 * READY_S):     # a loaded machine: the models take long to load
            raise RuntimeError(f"the live companion never processed a frame (see {out / 'companion.log'})")
        # The video plays from the companion's first frame, before this process hears of it: start
        # the tlog at the video position of the latest track list's frame k (DEBUG_FLOAT_ARRAY
        # array_id), so that telemetry and the ground station's commands meet the frames they
        # were recorded with (starting at frame 1 put every command 15-30 frames late).
        fps = float(json.loads((rec / "meta.json").read_text())["fps"])
        last = ap.wait_for(lambda r: r.msg.get_type() == "DEBUG_FLOAT_ARRAY" and r.msg.array_id > 0, 2.0) \
            or ap.of_type("DEBUG_FLOAT_ARRAY")[-1]
        ap.start(FIRST_FRAME_IN_TLOG_S + (last.msg.array_id - 1) / fps + (time.monotonic() - last.t))
        end = time.monotonic() + 60.0
        while proc.poll() is None and time.monotonic() < end:
            ap.poll(0.1)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        logf.close()
        ap.close()


def reacquired_right(rec: Path, target_csv: Path, window) -> tuple[int, int]:
    """(re-acquisitions whose new box has IoU ≥ 0.5 with the selected gt object, all) in a window."""
    from companion.outputs.target_log import read_target_log
    from dmtrack.boxes import iou_matrix
    from dmtrack.formats.mot import read_mot_results

    gt = read_mot_results(rec / "gt" / "gt.txt")
    log = read_target_log(target_csv)
    right = total = 0
    for i in np.flatnonzero(log["reacquired"]):
        f = int(log["frame"][i])
        if not window.first <= f <= window.last:
            continue
        total += 1
        row = (gt.frame == f) & (gt.id == window.target_id)
        right += bool(row.any() and iou_matrix(gt.xyxy[row], log["xyxy"][i][None])[0, 0] >= 0.5)
    return right, total


def main() -> int:
    from companion.sim.selection_score import score_run
    from companion.target import TargetConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="2000-2005",
                   help="A-B or comma list: the test split 2000-2999 (tables), or the tune split 1000-1999 "
                        "(choosing the Target's thresholds; never reported as a result)")
    p.add_argument("--live", action="store_true", help="also play each recording live over UDP")
    p.add_argument("--rescore", action="store_true", help="score the runs already under bench/out/selection/runs")
    p.add_argument("--target-only", action="store_true",
                   help="replay the Target alone on the inputs the replays saved (target_inputs.pkl): a "
                        "threshold sweep without tracker runs; runs go to runs/<rec>_target<overrides>")
    p.add_argument("--target", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a TargetConfig field in the replays (repeatable; tune seeds only), "
                        "e.g. --target switch_gate=0 (the id-switch rule off)")
    args = p.parse_args()
    target = {}
    for item in args.target:
        key, _, value = item.partition("=")
        try:
            kind = type(getattr(TargetConfig(), key))
            if kind is bool and value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(value)
            target[key] = value.lower() in ("true", "1") if kind is bool else kind(value)
        except (AttributeError, ValueError):
            p.error(f"--target {item}: not FIELD=VALUE with a TargetConfig field")
    if "-" in args.seeds:
        lo, hi = (int(v) for v in args.seeds.split("-"))
        seeds = list(range(lo, hi + 1))
    else:
        seeds = [int(v) for v in args.seeds.split(",")]
    from dmtrack.splits import split_of

    try:
        splits = {split_of(s) for s in seeds}
    except ValueError as exc:
        p.error(f"--seeds: {exc}")
    if target and splits != {"tune"}:
        p.error("--target: overrides are for choosing defaults, on the tune split (1000-1999) only")
    if not splits <= {"tune", "test"} or len(splits) != 1:
        p.error(f"--seeds: all in the tune split (1000-1999) or all in the test split (2000-2999), got {args.seeds}")
    rows = []
    for seed in seeds:
        rec = make_recording(seed)
        for mode in ("replay", "live") if args.live else ("replay",):
            tag = "".join(f"_{k}={v}" for k, v in sorted(target.items()))
            out = OUT / "runs" / f"{rec.name}_{mode}{tag}"
            if args.target_only:
                out = OUT / "runs" / f"{rec.name}_target{tag}"
                replay_target(OUT / "runs" / f"{rec.name}_replay", out, target)
            elif not (args.rescore and (out / "target.csv").exists()):
                replay(rec, out, target) if mode == "replay" else live(rec, out)
            summary = json.loads((out / "summary.json").read_text())
            expected = int(json.loads((rec / "meta.json").read_text())["frames"])
            if int(summary.get("frames", expected)) < expected:   # a video cut short scores as lost frames
                print(f"WARNING {rec.name} {mode}: {summary['frames']} of {expected} frames processed "
                      f"(recording incomplete? delete {rec} and run again)", flush=True)
            # the k-th selection the companion resolved answers the k-th selecting command: refused
            # (NOTHING_THERE, the ground station told) when it selected nothing
            answers = [e["selected"] for e in summary.get("selection_events", []) if e["event"] in ("point", "rect", "id")]
            for k, w in enumerate(score_run(rec, out / "target.csv")):
                gaps = [g for g in w.gaps if g[1] - g[0] + 1 >= 3]   # gaps of ≥ 3 frames (0.1 s)
                rows.append({"rec": rec.name, "mode": mode, "target": w.target_id, "window": [w.first, w.last],
                             "visible": w.visible, "share": w.share,
                             "gaps": len(gaps), "gaps_coasting": float(np.mean([g[2] for g in gaps])) if gaps else None,
                             "gaps_recovered_0.5s": sum(g[3] <= 0.5 for g in gaps),
                             "reacquisitions": summary["reacquisitions"],
                             "refused": k < len(answers) and answers[k] is None,
                             "reacquired_right": reacquired_right(rec, out / "target.csv", w)})
                r = rows[-1]
                print(f"{r['rec']:14s} {mode:6s} target {r['target']:3d} frames {w.first}-{w.last}: "
                      f"{r['share']:.1%} of {w.visible} visible frames; gaps ≥ 0.1 s {r['gaps']} "
                      f"(recovered ≤ 0.5 s: {r['gaps_recovered_0.5s']}); re-acquisitions in the window "
                      f"{r['reacquired_right'][0]} right / {r['reacquired_right'][1]}"
                      f"{'  (selection REFUSED)' if r['refused'] else ''}",
                      flush=True)
    for mode in ("replay", "live"):
        shares = [r["share"] for r in rows if r["mode"] == mode]
        if shares:
            bar = 0.95 if mode == "replay" else 0.80
            taken = [r["share"] for r in rows if r["mode"] == mode and not r["refused"]]
            print(f"{mode}: {len(shares)} windows, min {min(shares):.1%}, median {np.median(shares):.1%}, "
                  f"windows ≥ {bar:.0%}: {sum(s >= bar for s in shares)}/{len(shares)} "
                  f"(refused selections counted as 0 %); of the {len(taken)} selections taken: "
                  f"{sum(s >= bar for s in taken)}/{len(taken)}")
    (OUT / "results.json").write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
