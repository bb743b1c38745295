"""`dmtrack eval` — score tracking results against ground truth.

  dmtrack eval --gt GT --res RESULTS [--format mot|visdrone] [--json]

GT and RESULTS are files (one sequence) or folders (MOT: GT/<seq>/gt/gt.txt or GT/<seq>/gt.txt;
VisDrone: GT/annotations/<seq>.txt or GT/<seq>.txt; results RESULTS/<seq>.txt). Prints a table
with one row per sequence and COMBINED (rates in %), or the full result as JSON.
"""
from __future__ import annotations

import argparse

from companion.cli.errors import CliError


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("eval", help="score tracking results (HOTA, MOTA, IDF1, ...)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gt", required=True, help="ground-truth file or folder")
    p.add_argument("--res", required=True, help="result file or folder of <seq>.txt")
    p.add_argument("--format", dest="protocol", choices=("mot", "visdrone"), default="mot",
                   help="file format and protocol: MOTChallenge (default) or the VisDrone-MOT toolkit's")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    from dmtrack.eval import EvalError, evaluate
    from dmtrack.formats import FormatError

    try:
        result = evaluate(args.gt, args.res, args.protocol)
    except (FormatError, EvalError, FileNotFoundError) as exc:
        raise CliError(str(exc)) from exc
    print(result.to_json() if args.json else result.table())
    return 0
