"""``catheter-sim calibration-session record DIR [--seed S]``: record a calibration session on
the simulated bench into ``DIR`` (``DIR/session.json`` and ``DIR/frames/``), in the format
``catheter-slave calibrate`` reads (``sim.calibration_session``). Progress on stderr; the
session file's path on stdout, or ``{"session": PATH, "free_space", "loaded",
"response_frames", "wall_press_rows"}`` with ``--json``. ``python -m sim.calibration_session
record DIR`` does the same.
"""
from __future__ import annotations

import argparse
import json
import sys

from shared.cli import UsageError, print_json
from sim.commands._bench_args import add_bench_name_argument


def configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    sub.required = True
    rec = sub.add_parser("record", help="record a calibration session into a directory")
    rec.add_argument("out_dir", metavar="DIR")
    rec.add_argument("--seed", type=int, default=0, help="noise seed of the simulated bench (default %(default)s)")
    rec.add_argument("--samples-per-handle", type=int, help="force-deflection samples per knob position")
    rec.add_argument("--bench-set", action="append", default=[], metavar="KEY=VALUE",
                     help="bench parameter override, dotted key; repeatable")
    add_bench_name_argument(rec)
    rec.add_argument("--json", action="store_true", help="print a summary as one JSON object")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from sim.calibration_session import SessionPlan, generate_session
    from sim.config import load_bench, parse_overrides, with_overrides
    plan = SessionPlan()
    if args.samples_per_handle is not None:
        if args.samples_per_handle < 1:
            raise UsageError(f"--samples-per-handle: expected >= 1, got {args.samples_per_handle}")
        plan = replace(plan, samples_per_handle=args.samples_per_handle)
    cfg = with_overrides(load_bench(args.bench), parse_overrides(args.bench_set))

    def progress(msg: str) -> None:
        print(f"\r{msg}   ", end="", file=sys.stderr, flush=True)

    path = generate_session(args.out_dir, cfg, plan, args.seed, progress=progress)
    print(file=sys.stderr)
    if args.json:
        s = json.loads(path.read_text())
        print_json({"session": str(path), "free_space": len(s["free_space"]), "loaded": len(s["loaded"]),
                    "response_frames": len(s.get("response_record", {"t": []})["t"]),
                    "wall_press_rows": sum(len(p["rows"]) for p in s["wall_presses"])})
    else:
        print(path)
    return 0
