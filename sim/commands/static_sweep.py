"""``catheter-sim static-sweep``: free-space tip angle vs knob displacement, pushing then pulling
(thesis §6.3.1; see :func:`sim.experiments.static_sweep`)."""
from __future__ import annotations

import argparse

from shared.cli import print_json
from sim.commands._bench_args import add_bench_arguments, bench_from_args
from sim.experiments import static_sweep


def configure(parser: argparse.ArgumentParser) -> None:
    add_bench_arguments(parser)
    parser.add_argument("--step-mm", type=float, default=1.0, help="knob step, mm (default 1)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    if not args.step_mm > 0 or args.step_mm > 21:
        raise ValueError(f"--step-mm must be in (0, 21], got {args.step_mm}")
    result = static_sweep(bench_from_args(args), step_mm=args.step_mm)
    if args.json:
        print_json(result)
        return 0
    print(f"{'handle_mm':>10} {'tip_angle_deg':>14}  direction")
    for d, a, s in zip(result["handle_mm"], result["tip_angle_deg"], result["direction"]):
        print(f"{d:10.2f} {a:14.2f}  {s}")
    return 0
