"""``catheter-master report SESSION.mcap``: PNG plots and a JSON summary of a session log."""
from __future__ import annotations

import argparse
from pathlib import Path

from shared.cli import print_json


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="SESSION.mcap")
    p.add_argument("--out", metavar="DIR", help="output folder (default: SESSION_report/ beside the log)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args) -> int:
    from master.report import write_report
    log = Path(args.log)
    if not log.is_file():
        raise ValueError(f"log: no such file {args.log!r}")
    out = Path(args.out) if args.out else log.with_name(log.stem + "_report")
    summary = write_report(log, out)
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {', '.join(summary['plots'])} and summary.json in {out}")
    return 0
