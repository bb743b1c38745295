"""`dmtrack` — the command-line entry point. Each subcommand lives in companion/cli/<name>.py and
provides `add_parser(subparsers)` (registering its own arguments) and `run(args) -> int`."""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from companion.cli.errors import CliError

SUBCOMMANDS = ("track", "eval", "train")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dmtrack", description="DMTrack multi-object tracking: track, evaluate, train.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"companion.cli.{name}")
        p = module.add_parser(sub)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except CliError as exc:  # a clear message, no traceback
        print(f"dmtrack {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
