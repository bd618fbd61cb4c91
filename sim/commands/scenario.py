"""``catheter-sim scenario NAME [--set key=value ...] [--json]``: a closed-loop scenario.

Runs the slave's core (estimation, control, safety) against the simulated bench faster than
real time and prints the metrics (docs/commands.md keys: fti_gfs, fti_fixed_handle_gfs, fti_ratio,
in_band_frac, rms_error_gf, steady_state_error_gf, max_force_gf, contact_loss_frac,
freq_est_hz, resync_cycles, force_est_rmse_gf; null where a scenario does not define one).
The slave runs on ``--calibration FILE`` (a ``catheter-slave calibrate`` file), else on the
bench's own: the first run on a bench configuration records a calibration session on it and
fits it with ``catheter-slave calibrate``'s code (both cached in the per-user cache directory);
progress goes to stderr.
"""
from __future__ import annotations

import argparse

from shared.cli import print_json
from sim.commands._bench_args import add_bench_name_argument


def configure(parser: argparse.ArgumentParser) -> None:
    from sim.scenarios import SCENARIOS
    parser.add_argument("name", choices=list(SCENARIOS), metavar="NAME",
                        help="one of: " + ", ".join(f"{k} ({v[1]})" for k, v in SCENARIOS.items()))
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                        help="scenario setting (setpoint_gf, feedback, compensation, tissue.freq_hz, "
                             "tissue.amplitude_mm, duration_s, seed, vision, ...), bench.<key> or slave.<key>")
    add_bench_name_argument(parser)
    parser.add_argument("--calibration", metavar="FILE",
                        help="calibration file the slave runs on (default: record and fit the bench's own, cached)")
    parser.add_argument("--json", action="store_true", help="print the metrics as one JSON line")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    from sim.scenarios import run_scenario
    out = run_scenario(args.name, args.settings, verbose=not args.quiet, calibration=args.calibration,
                       bench=args.bench)
    if args.json:
        print_json(out)
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0
