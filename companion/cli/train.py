"""`dmtrack train`: train a learned motion model (predictor + MotionGate) on ground-truth tracks.

    dmtrack train --data sim:bench/out/motion_data/train/hover [--data KIND:PATH ...] --out deform.pt
                  [--motion deform|mamba|lstm] [--config train.yaml] [--epochs N] [--batch-size B]
                  [--lr LR] [--seed S] [--max-windows M] [--workdir DIR] [--resume] [--device cpu|cuda]

KIND is mot | visdrone | uavdt | sim (see dmtrack.train.data). Multi-GPU / multi-node: run it under
torchrun (`torchrun --nproc_per_node 2 -m companion.cli.main train ...`); rank 0 writes the log,
checkpoints and weights. Command-line values override the config file.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import shlex
import sys
from datetime import datetime, timezone

from companion.cli.errors import CliError

log = logging.getLogger(__name__)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("train", help="train a learned motion model", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", action="append", required=True, metavar="KIND:PATH",
                   help="ground-truth tracks: mot | visdrone | uavdt | sim, then a file or folder (repeatable)")
    p.add_argument("--out", required=True, metavar="WEIGHTS", help="weights file to write (.pt)")
    p.add_argument("--motion", choices=("deform", "mamba", "lstm"), default=None, help="predictor (default: config's, deform)")
    p.add_argument("--config", metavar="FILE", help="YAML with TrainConfig fields (model:, augment: sub-maps)")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--max-windows", type=int, help="cap on training windows (random subset), 0 = all")
    p.add_argument("--workdir", help="checkpoints and log.csv (default: <out>.run/)")
    p.add_argument("--resume", action="store_true", help="continue from <workdir>/last.pt")
    p.add_argument("--device", help="cpu | cuda | cuda:N (default: cuda when present)")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    return p


def run(args) -> int:
    try:
        from dmtrack.train.data import DataError, parse_spec
        from dmtrack.train.loop import TrainConfig, load_train_config, train
    except ImportError as exc:  # torch missing
        raise CliError(f"training needs torch: {exc}") from exc
    for spec in args.data:
        try:
            parse_spec(spec)
        except DataError as exc:
            raise CliError(str(exc)) from exc
    try:
        cfg = load_train_config(args.config) if args.config else TrainConfig()
        over = {k: v for k, v in {"epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr,
                                  "seed": args.seed, "max_windows": args.max_windows}.items() if v is not None}
        if args.motion:
            over["model"] = dataclasses.replace(cfg.model, predictor=args.motion)
        cfg = dataclasses.replace(cfg, **over)
    except (OSError, ValueError, TypeError) as exc:  # TypeError: a YAML value of the wrong type
        msg = str(exc)
        raise CliError(msg if args.config and args.config in msg else f"{args.config or 'config'}: {msg}") from None
    meta = {
        "command": "dmtrack " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["train"] else "dmtrack train (API)",
        "data": list(args.data),
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }
    try:
        summary = train(cfg, args.data, args.out, workdir=args.workdir, resume=args.resume,
                        device=args.device, progress=not args.no_progress, meta=meta)
    except DataError as exc:
        raise CliError(str(exc)) from exc
    print(f"wrote {args.out}: {cfg.model.predictor}, {summary['epochs']} epochs, "
          f"{summary['train_windows']} train / {summary['val_windows']} val windows, "
          f"best val loss {summary['best_val_loss']:.4f}, {summary['wall_s']:.0f} s")
    return 0
