"""``catheter-sim frequency-response --freq F ...``: Table 6.1's features of the free-space
response to a sinusoidal knob command (thesis §6.3.2; see :func:`sim.experiments.frequency_response`)."""
from __future__ import annotations

import argparse
import math
import sys

from shared.cli import print_json
from sim.commands._bench_args import add_bench_arguments, bench_from_args
from sim.experiments import AMPLITUDE, CENTRE, WINDOW_S, frequency_response

COLUMNS = ("freq_hz", "tip_freq_hz", "loop_width_mm", "path_length_mm", "phi_min_deg", "phi_max_deg", "delay_s")


def configure(parser: argparse.ArgumentParser) -> None:
    add_bench_arguments(parser)
    parser.add_argument("--freq", type=float, nargs="+", required=True, metavar="F",
                        help="actuation frequencies, Hz (0 < F <= 5)")
    parser.add_argument("--centre-mm", type=float, default=CENTRE * 1e3, help="sinusoid centre, mm (default 14)")
    parser.add_argument("--amplitude-mm", type=float, default=AMPLITUDE * 1e3, help="sinusoid amplitude, mm (default 6)")
    parser.add_argument("--window-s", type=float, default=WINDOW_S, help="analysis window per frequency, s (default 20)")
    parser.add_argument("--json", action="store_true", help="print one JSON array of rows")


def run(args: argparse.Namespace) -> int:
    for f in args.freq:
        if not (math.isfinite(f) and 0 < f <= 5):
            raise ValueError(f"--freq must be in (0, 5] Hz, got {f}")
    if not (math.isfinite(args.window_s) and 0 < args.window_s <= 600):
        raise ValueError(f"--window-s must be in (0, 600], got {args.window_s}")
    cfg = bench_from_args(args)
    print(f"frequency response at {len(args.freq)} frequencies ...", file=sys.stderr, flush=True)
    rows = frequency_response(cfg, args.freq, centre=args.centre_mm * 1e-3, amplitude=args.amplitude_mm * 1e-3,
                              window_s=args.window_s, progress=True)
    if args.json:
        print_json([{k: (v if math.isfinite(v) else None) for k, v in r.items()} for r in rows])
        return 0
    print(" ".join(f"{c:>14}" for c in COLUMNS))
    for r in rows:
        print(" ".join(f"{r[c]:14.3f}" if math.isfinite(r[c]) else f"{'-':>14}" for c in COLUMNS))
    return 0
