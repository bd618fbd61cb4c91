"""``catheter-sim reproduce --out DIR [--quick] [--only ITEM ...] [--json]``: the thesis' tables
and key figures re-run on the simulated bench (``sim.reproduce``): ``DIR/results.json``,
``DIR/report.md`` and a PNG per figure. ``--json`` prints the results document (rows and
summary) as one line; progress goes to stderr."""
from __future__ import annotations

import argparse
from pathlib import Path

from shared.cli import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    parser.add_argument("--quick", action="store_true",
                        help="smaller samples and fewer cases (under 10 minutes on 2 cores)")
    parser.add_argument("--only", action="append", default=[], metavar="ITEM",
                        help="run only the rows of this thesis item or id prefix (repeatable), e.g. table-6.1")
    parser.add_argument("--json", action="store_true", help="print results.json's document as one line")


def run(args: argparse.Namespace) -> int:
    from sim.reproduce import report, runner
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: not a directory")
    runner.select(args.only)                          # a bad --only fails before any work
    rows, ctx, wall = runner.run(out, quick=args.quick, only=args.only)
    doc = report.write(out, rows, ctx, wall, args.quick)
    if args.json:
        print_json(doc)
    else:
        s = doc["summary"]
        print(f"{s['passed']}/{s['rows']} rows pass ({s['fitted']} fitted, {s['unmeasured']} not measured); "
              f"report: {out / 'report.md'}")
    return 0
