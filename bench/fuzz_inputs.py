"""Fuzz every input file through the programs' real entry points (issue 18), and count.

    python bench/fuzz_inputs.py --profile bench                      # 10,000 mutated inputs per reader
    python bench/fuzz_inputs.py --profile ci                         # 200 per reader (as tests/test_fuzz_inputs.py)
    python bench/fuzz_inputs.py --examples 2000 --readers tlog ulog  # a part
    python bench/fuzz_inputs.py --profile bench --json out.json --keep-failures fail/

The readers, mutations and the contract are those of tests/fuzz_kit.py (its docstring). Unlike the
test, a violation does not stop the run: every run is counted (exit 0 / exit 2, by mutation) and
each violation is listed with the mutation, the command and the end of stderr; --keep-failures
saves the inputs that broke the contract. ``--seed`` picks hypothesis' draw (the same seed draws
the same inputs); ``--subprocess N`` runs the first N inputs of each reader as true subprocesses.
Exit status 1 when any run broke the contract.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

import fuzz_kit as fk  # noqa: E402

PROFILES = {"ci": 200, "bench": 10_000}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--profile", choices=sorted(PROFILES), default="ci")
    p.add_argument("--examples", type=int, help="mutated inputs per reader (overrides the profile)")
    p.add_argument("--readers", nargs="+", choices=[r.name for r in fk.READERS], help="default: all")
    p.add_argument("--seed", type=int, default=18, help="hypothesis seed (default 18, the CI test's)")
    p.add_argument("--subprocess", type=int, default=3, help="true subprocess runs per reader (default 3)")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per run before it counts as a hang")
    p.add_argument("--minutes", type=float, help="time budget per reader (the counts so far are reported)")
    p.add_argument("--json", help="write the tallies here")
    p.add_argument("--keep-failures", help="folder for the inputs that broke the contract")
    args = p.parse_args(argv)
    n = args.examples or PROFILES[args.profile]
    with tempfile.TemporaryDirectory(prefix="fuzz_inputs_", dir="/dev/shm" if Path("/dev/shm").is_dir() else None) as tmp:
        seeds = fk.build_seeds(Path(tmp) / "seeds")
        tallies = []
        t0 = time.perf_counter()
        for reader in fk.READERS:
            if args.readers and reader.name not in args.readers:
                continue
            if not reader.available(seeds):
                print(f"{reader.name:14s} skipped: no seed file", flush=True)
                continue
            t = fk.fuzz_reader(reader, seeds, Path(tmp) / "work", n, timeout_s=args.timeout,
                               hypothesis_seed=args.seed, subprocess_examples=args.subprocess,
                               budget_s=args.minutes * 60 if args.minutes else None,
                               keep_failures=Path(args.keep_failures) if args.keep_failures else None)
            tallies.append(t)
            print(f"{t.reader:14s} {t.runs:6d} runs ({t.subprocess_runs} subprocess): exit 0 {t.exit0:6d}, exit 2 "
                  f"{t.exit2:6d}, violations {len(t.failures)}; slowest {t.slowest_s:.2f} s, {t.wall_s:.0f} s wall, "
                  f"{t.cpu_s:.0f} s CPU" + (" (time budget spent)" if t.stopped else ""), flush=True)
            for op, entry, bad, err, saved in t.failures[:5]:
                tail = " | ".join(err.strip().splitlines()[-2:])[-300:]
                print(f"    {op}: {entry}: {bad}: {tail}" + (f" [{saved}]" if saved else ""), flush=True)
    total = sum(t.runs for t in tallies)
    bad = sum(len(t.failures) for t in tallies)
    print(f"total: {total} runs over {len(tallies)} readers, {bad} contract violations, {time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"command": " ".join(sys.argv), "examples": n, "seed": args.seed,
                                               "readers": [t.as_dict() for t in tallies]}, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
