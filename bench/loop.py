"""Control-loop timing: the slave core at 500 Hz in real time, with estimation running.

The RateLoop drives ``world.advance(t); core.tick(t)`` on the monotonic clock against the
simulated bench, in force mode with motion compensation on a moving wall, so the force
estimator (one PRB solve per camera frame) and the tissue Kalman filter run as they would
on hardware. The simulator's own integration is inside the tick, so the figures are an
upper bound on the core's share. Prints one JSON object:

    {"rate_hz", "duration_s", "ticks", "overruns", "overrun_share", "skipped",
     "jitter_p50_us", "jitter_p99_us", "jitter_max_us", "work_p99_us", "core_p99_us"}

Run: ``python bench/loop.py --json [--duration 10] [--rate 500]``.
"""
from __future__ import annotations

import argparse
import sys
import time

import _bench  # first: import path (bench/sim.py must not shadow the sim package)
import numpy as np

from shared.contract.targets import Command, CommandKind, Mode, ServoTarget
from shared.units import GF
from sim.scenarios.setup import build_slave, moving_wall_bench
from slave.loop import RateLoop


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of real time (default 10)")
    ap.add_argument("--rate", type=float, default=500.0, help="loop rate, Hz (default 500)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON line")
    args = ap.parse_args(argv)
    if not args.duration > 0 or not args.rate > 0:
        print("error: --duration and --rate must be positive", file=sys.stderr)
        return 2

    world, cfg = moving_wall_bench(freq_hz=0.37, amplitude=0.005, wall_y=0.026)
    world.force_sensor.bias()
    core = build_slave(world, cfg, feedback="estimated", rate_hz=args.rate)
    seq = {"n": 0}
    core_times: list[float] = []
    t0 = {"t": None}

    loop = RateLoop(args.rate, lambda now: tick_world(now))

    def tick_world(now: float) -> None:
        if t0["t"] is None:
            t0["t"] = now
            core.submit_command(Command(CommandKind.ENABLE, 1, 0.0), 0.0)
        t = now - t0["t"]
        world.advance(t)
        seq["n"] += 1
        core.submit_target(ServoTarget(Mode.FORCE, 20 * GF, True, seq["n"], t), t)
        c0 = time.perf_counter()
        core.tick(t)
        core_times.append(time.perf_counter() - c0)

    print("bench/loop: running", args.duration, "s at", args.rate, "Hz", file=sys.stderr, flush=True)
    stats = loop.run(duration=args.duration)
    out = stats.to_dict()
    out["duration_s"] = args.duration
    out["core_p99_us"] = float(np.percentile(np.asarray(core_times) * 1e6, 99)) if core_times else None
    out["core_p50_us"] = float(np.percentile(np.asarray(core_times) * 1e6, 50)) if core_times else None
    st = core.state
    out["faults"] = list(st.faults) if st is not None else []
    _bench.emit(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
