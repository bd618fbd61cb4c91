"""Control-loop timing: the slave core at 500 Hz (or ``--rate``) in real time, estimation running.

The RateLoop drives ``world.advance(t); core.tick(t)`` on the monotonic clock against the
simulated bench, in force mode with motion compensation on a moving wall, so the force
estimator (one PRB solve per camera frame) and the tissue Kalman filter run as they would
on hardware. The per-frame force estimate runs on the core's frame worker thread (``--inline``
puts it back on the control thread). ``--realtime`` runs the control thread under SCHED_FIFO
with memory locked (``slave.realtime``), and starts ``--load`` CPU-bound processes (default 2)
beside it for the duration. Prints one JSON object:

    {"rate_hz", "duration_s", "ticks", "overruns", "overrun_share", "skipped",
     "jitter_p50_us", "jitter_p99_us", "jitter_max_us",
     "work_p99_us", "work_p50_us",      # the slave's own work per tick: core.tick
     "tick_work_p99_us",                # the whole tick, the simulator's integration included
     "frame_worker", "realtime", "load_processes", "faults"}

Run: ``python bench/loop.py --json [--duration 10] [--rate 500] [--realtime] [--load 2] [--inline]``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import _bench  # first: import path (bench/sim.py must not shadow the sim package)
import numpy as np

from shared.contract.targets import Command, CommandKind, Mode, ServoTarget
from shared.units import GF
from sim.scenarios.setup import build_slave, moving_wall_bench
from slave.loop import RateLoop

BURN = "while True: pass"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of real time (default 10)")
    ap.add_argument("--rate", type=float, default=500.0, help="loop rate, Hz (default 500)")
    ap.add_argument("--realtime", action="store_true", help="SCHED_FIFO + mlockall for the control thread")
    ap.add_argument("--load", type=int, default=None,
                    help="CPU-bound processes to run beside the loop (default 2 with --realtime, else 0)")
    ap.add_argument("--worker", choices=("process", "thread", "inline"), default="process",
                    help="where the per-frame estimate runs: a worker process (default), a worker thread, "
                         "or inline on the control thread")
    ap.add_argument("--inline", action="store_const", const="inline", dest="worker",
                    help="same as --worker inline")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON line")
    args = ap.parse_args(argv)
    load = args.load if args.load is not None else (2 if args.realtime else 0)
    if not args.duration > 0 or not args.rate > 0 or load < 0:
        print("error: --duration and --rate must be positive, --load >= 0", file=sys.stderr)
        return 2

    world, cfg = moving_wall_bench(freq_hz=0.37, amplitude=0.005, wall_y=0.026)
    world.force_sensor.bias()
    core = build_slave(world, cfg, feedback="estimated", rate_hz=args.rate)
    if args.worker != "inline":  # the same slave, its frame work in a worker
        core = type(core)(core.actuator, core.tracker, force_sensor=core.force_sensor,
                          calibration=core.calibration, config=core.config,
                          frame_worker=args.worker)
    seq = {"n": 0}
    core_times: list[float] = []
    t0 = {"t": None}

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

    loop = RateLoop(args.rate, tick_world, spin=0.0001)
    sys.setswitchinterval(1e-4)  # the worker thread hands the GIL back to the loop quickly
    hogs = [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(load)]
    rt = None
    try:
        if args.realtime:
            from slave.realtime import make_realtime
            rt = make_realtime(helpers=core.helper_threads)
            for problem in rt.problems:
                print(f"bench/loop: --realtime: {problem}", file=sys.stderr, flush=True)
        print(f"bench/loop: running {args.duration} s at {args.rate} Hz, {load} CPU-bound processes beside it, "
              f"load average {os.getloadavg()[0]:.2f}", file=sys.stderr, flush=True)
        stats = loop.run(duration=args.duration)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        core.close()
    out = stats.to_dict()
    out["tick_work_p99_us"] = out.pop("work_p99_us")
    ct = np.asarray(core_times) * 1e6
    out["work_p99_us"] = float(np.percentile(ct, 99)) if ct.size else None
    out["work_p50_us"] = float(np.percentile(ct, 50)) if ct.size else None
    out["duration_s"] = args.duration
    out["frame_worker"] = args.worker
    out["realtime"] = rt.to_dict() if rt is not None else None
    out["load_processes"] = load
    out["load_average_1min"] = os.getloadavg()[0]
    st = core.state
    out["faults"] = list(st.faults) if st is not None else []
    _bench.emit(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
