"""``catheter-sim limits --freq F ... [--waveform sine|cardiac] [--amplitude-mm A] --json``: per
tissue frequency, the best force RMS error any handle trajectory reaches on the simulated bench
within the slave's limits with the tissue motion known in advance (``sim.scenarios.oracle``),
beside the slave with the PID alone and with motion compensation on the same runs
(``sim.scenarios.limits``). Writes a PNG of the three curves (``--png``)."""
from __future__ import annotations

import argparse
import math
import sys

from shared.cli import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--freq", type=float, nargs="+", required=True, metavar="F", help="heart rates, Hz (0 < F <= 3)")
    parser.add_argument("--waveform", choices=("sine", "cardiac"), default="cardiac",
                        help="tissue motion: cardiac (with respiration) or sine (default %(default)s)")
    parser.add_argument("--amplitude-mm", type=float, default=5.0, help="tissue half excursion, mm (default 5)")
    parser.add_argument("--feedback", choices=("estimated", "measured"), default="estimated")
    parser.add_argument("--duration-s", type=float, help="scenario length, s (default: the scenario's)")
    parser.add_argument("--harmonics", type=int, default=4, help="heartbeat harmonics of the oracle's trajectory")
    parser.add_argument("--runs", type=int, default=30, help="bench runs the oracle's search may take per frequency")
    parser.add_argument("--quick", action="store_true", help="a smaller search: 3 harmonics, 14 bench runs, no refinement")
    parser.add_argument("--png", default="limits.png", metavar="FILE", help="plot of the three curves (default %(default)s)")
    parser.add_argument("--json", action="store_true", help='print {"rows": [...]}')


def run(args: argparse.Namespace) -> int:
    from sim.scenarios.limits import limits_row
    for f in args.freq:
        if not (math.isfinite(f) and 0 < f <= 3):
            raise ValueError(f"--freq must be in (0, 3] Hz, got {f}")
    if not (math.isfinite(args.amplitude_mm) and 0 < args.amplitude_mm <= 10):
        raise ValueError(f"--amplitude-mm must be in (0, 10], got {args.amplitude_mm}")
    if args.duration_s is not None and not (math.isfinite(args.duration_s) and 8 <= args.duration_s <= 600):
        raise ValueError(f"--duration-s must be in [8, 600], got {args.duration_s}")
    if not 1 <= args.harmonics <= 12 or not 2 <= args.runs <= 1000:
        raise ValueError("--harmonics must be in 1..12 and --runs in 2..1000")
    harmonics, runs, refine = (3, 14, 0) if args.quick else (args.harmonics, args.runs, 2)
    rows = []
    for f in sorted(args.freq):
        print(f"limits: {f:g} Hz ...", file=sys.stderr, flush=True)
        rows.append(limits_row(f, args.waveform, args.amplitude_mm, args.feedback, args.duration_s,
                               harmonics=harmonics, refine=refine, max_runs=runs, verbose=True))
    plot(rows, args.png, args.waveform, args.amplitude_mm)
    if args.json:
        print_json({"rows": rows, "png": args.png})
    else:
        print(f"{'freq_hz':>8} {'oracle_gf':>10} {'pid_gf':>8} {'comp_gf':>8}")
        for r in rows:
            print(f"{r['freq_hz']:8.2f} {r['oracle_rms_gf']:10.2f} {r['pid_rms_gf']:8.2f} {r['compensated_rms_gf']:8.2f}")
        print(f"plot: {args.png}")
    return 0


def plot(rows: list[dict], path: str, waveform: str, amplitude_mm: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    f = [r["freq_hz"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for key, label, style in (("oracle_rms_gf", "actuator's limit (tissue known in advance)", "k-o"),
                              ("pid_rms_gf", "PID alone", "C0-s"), ("compensated_rms_gf", "with compensation", "C1-^")):
        ax.plot(f, [r[key] for r in rows], style, label=label)
    ax.set(xlabel="heart rate (Hz)", ylabel="force RMS error (gf)", ylim=(0, None),
           title=f"Force error on a {waveform} wall, {amplitude_mm:g} mm")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
