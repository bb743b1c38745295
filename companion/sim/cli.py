"""``dmtrack-sim``: generate a recording (or many trajectories) from a preset and a seed."""
from __future__ import annotations

import argparse
import dataclasses
import logging
import shlex
import sys

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    from companion.sim.presets import preset_names

    p = argparse.ArgumentParser(prog="dmtrack-sim", description="Generate a UAV recording: video.mp4, flight.tlog, "
                                "frames.csv, camera.yaml, gt/gt.txt, gt_visdrone.txt, det.txt, gt_world.csv, meta.json.")
    p.add_argument("--preset", required=True, choices=preset_names())
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--out", required=True, help="output folder (one sequence; or the parent with --trajectories)")
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--fps", type=float)
    p.add_argument("--detector", choices=("clean", "visdrone"),
                   help="detector-noise model (default: the preset's, clean; see companion.sim.detector)")
    p.add_argument("--delay", type=float, help="true capture delay in seconds (meta.json capture_delay_s)")
    p.add_argument("--no-video", action="store_true", help="skip rendering: gt/det/tlog/frames only (fast)")
    p.add_argument("--noise-off", action="store_true", help="no telemetry/detector/sensor noise, no frame jitter")
    p.add_argument("--attitude-from", metavar="FILE", help="real attitude (and velocity) from a .ulg or .tlog")
    p.add_argument("--attitude-offset", type=float, default=0.0, help="seconds into the real log to start")
    p.add_argument("--command", action="append", default=[], metavar="FRAME:KIND[:ID]",
                   help="GCS command at FRAME: track_point:ID, track_rect:ID, select:ID or stop (repeatable)")
    p.add_argument("--crf", type=int, help="libx264 CRF (higher = smaller)")
    p.add_argument("--trajectories", type=int, metavar="N",
                   help="trajectories-only mode: N sequences (seeds seed..seed+N-1), gt.txt each")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from tqdm import tqdm

    from companion.sim.generate import generate, generate_trajectories, parse_command
    from companion.sim.presets import get_preset

    argv_list = sys.argv[1:] if argv is None else list(argv)
    try:
        over = {"frames": args.frames, "command_line": "dmtrack-sim " + shlex.join(argv_list)}
        for k in ("width", "height", "fps"):
            if getattr(args, k) is not None:
                over[k] = getattr(args, k)
        if args.detector is not None:
            over["detector"] = args.detector
        if args.delay is not None:
            over["capture_delay_s"] = args.delay
        if args.attitude_from:
            over["attitude_from"] = args.attitude_from
            over["attitude_offset_s"] = args.attitude_offset
        over["commands"] = tuple(parse_command(c) for c in args.command)
        over["video"] = not args.no_video
        cfg = get_preset(args.preset, seed=args.seed, **over)
        if args.crf is not None:
            cfg = dataclasses.replace(cfg, render=dataclasses.replace(cfg.render, crf=args.crf))
        if args.noise_off:
            cfg = cfg.noise_off()
        if args.trajectories:
            with tqdm(total=args.trajectories, unit="seq", desc=args.preset) as bar:
                paths = generate_trajectories(cfg, args.out, args.trajectories, progress=bar)
            print(f"wrote {len(paths)} trajectory sequences under {args.out}")
            return 0
        with tqdm(total=cfg.frames, unit="frame", desc=args.preset) as bar:
            rec = generate(cfg, args.out, progress=bar)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        print(f"dmtrack-sim: error: {exc}", file=sys.stderr)
        return 2
    s = rec.stats
    print(f"wrote {rec.root}: {cfg.frames} frames, {s['gt_rows']} gt rows ({s['ids']} ids), {s['det_rows']} detections"
          + (f", render+encode {s['render_encode_fps']:.1f} frames/s" if "render_encode_fps" in s else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
