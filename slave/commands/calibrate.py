"""``catheter-slave calibrate SESSION -o CAL.json``: fit a catheter's calibration file from a
recorded calibration session (format: ``sim/calibration_session.py``; ``catheter-sim
calibration-session record DIR`` records one on the simulated bench). The project's only
fitter: the scenarios, the demo and ``catheter-slave run --sim`` run on what it writes.

Prints the fit quality (handle map, EI, PRB 3R tip error, force-index classes, response, τ_d(f),
wall friction) on stdout, or one JSON object with ``--json``; a progress bar on stderr while the
frames are processed.
"""
from __future__ import annotations

import argparse

from shared.calibration import save_calibration
from shared.cli import print_json


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="SESSION", help="calibration session JSON file")
    p.add_argument("-o", "--output", required=True, metavar="CAL.json", help="calibration file to write")
    p.add_argument("--catheter-id", help="catheter id stored in the file (default: the session's)")
    p.add_argument("--prb-objective", choices=("pose", "force"), default="pose",
                   help="what the PRB polish fits: tip poses, or the sensorless force estimate")
    p.add_argument("--json", action="store_true", help="print the fit report as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    from slave.calibrate import ProgressBar, calibrate_session, format_report
    bar = None if args.no_progress else ProgressBar()
    try:
        cal, report = calibrate_session(args.session, args.catheter_id, progress=bar, prb_objective=args.prb_objective)
    finally:
        if bar is not None:
            bar.close()
    save_calibration(cal, args.output)
    report["output"] = str(args.output)
    if args.json:
        print_json(report)
    else:
        print(format_report(report))
        print(f"wrote {args.output}")
    return 0
