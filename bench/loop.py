"""Control-loop timing: the slave core at 500 Hz (or ``--rate``) in real time, estimation running.

The RateLoop drives ``world.advance(t); core.tick(t)`` on the monotonic clock against the
simulated bench, in force mode with motion compensation on a moving wall, so the force
estimator (one PRB solve per camera frame) and the tissue Kalman filter run as they would
on hardware. The per-frame force and tissue estimate runs in the core's frame worker:
``--worker process`` (default: a forked process, sharing no interpreter lock with the loop),
``thread`` or ``inline`` (on the control thread; ``--inline`` says the same). ``--realtime``
runs the control thread under SCHED_FIFO with memory locked (``slave.realtime``), and starts
``--load`` CPU-bound processes (default 2) beside it for the duration. ``--bare`` times a
RateLoop with an empty tick under the same conditions instead: the floor the machine sets.

``--hardware`` takes the plant out of the slave's process, as a hardware user has it: the
emulated bench (``catheter-sim bench``: the ASCII Zaber stage on a pty, the Net F/T box on UDP,
the camera as an MJPEG stream, its tissue beating) runs in its own process and the slave core
runs on its real drivers (``catheter-slave run``'s, the camera opened in the vision worker
process), with the hardware demo's staleness limits; the tick is ``core.tick`` alone. With
``--realtime`` the emulated bench runs under SCHED_RR at ``BENCH_PRIORITY``, below the control
thread, and on a CPU of its own, the slave's threads on the others (``cpus_pinned``): real
devices do not share the slave's CPUs. An emulator starved by the CPU-bound neighbours would
show up as a lost device (a fault, then a loop that only holds), and one sharing the control
thread's CPU as stalls that no slave on hardware has.
Prints one JSON object:

    {"rate_hz", "duration_s", "ticks", "overruns", "overrun_share", "skipped",
     "jitter_p50_us", "jitter_p99_us", "jitter_max_us",
     "work_p99_us", "work_p50_us",      # the slave's own work per tick: core.tick
     "work_over_period",                # ticks whose core.tick alone took longer than a period
     "tick_work_p99_us",                # the whole tick, the simulator's integration included
     "steal_ms",                        # CPU time the hypervisor took from this machine meanwhile
     "frame_worker", "realtime", "load_processes", "hardware", "devices_realtime", "cpus_pinned", "faults",
     "mode", "contact", "force_estimate_gf"}     # the slave's state at the end

A skipped tick is the loop's, whatever took the time. On a virtual machine the hypervisor
takes the CPU at times (``steal_ms``, from ``/proc/stat``, counted in 10 ms ticks): ``--bare``
shows what that does to an empty tick, and it shows in a thread's CPU time as well, so no
per-tick figure tells it from work.

Run: ``python bench/loop.py --json [--duration 10] [--rate 500] [--realtime] [--load 2]
[--worker process|thread|inline] [--bare]``.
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
from sim.commands.demo import stop_process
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
    ap.add_argument("--bare", action="store_true", help="an empty tick instead of the slave: the machine's floor")
    ap.add_argument("--hardware", action="store_true",
                    help="the slave on its drivers against `catheter-sim bench` in its own process")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON line")
    args = ap.parse_args(argv)
    load = args.load if args.load is not None else (2 if args.realtime else 0)
    if not args.duration > 0 or not args.rate > 0 or load < 0:
        print("error: --duration and --rate must be positive, --load >= 0", file=sys.stderr)
        return 2

    if args.bare:
        return _bare(args, load)
    world = bench = None
    devices_rr = None
    pinned = None
    if args.hardware:
        bench, core = _hardware_slave(args)
        devices_rr = os.sched_getscheduler(bench.pid) == os.SCHED_RR  # the emulated bench's policy
        if args.realtime:
            pinned = _pin_apart(bench.pid)
    else:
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
        # the simulated bench runs on time since the start; drivers stamp with the monotonic clock
        t = now - t0["t"] if world is not None else now
        if seq["n"] == 0:
            core.submit_command(Command(CommandKind.ENABLE, 1, 0.0), t)
        if world is not None:
            world.advance(t)
        seq["n"] += 1
        core.submit_target(ServoTarget(Mode.FORCE, 20 * GF, True, seq["n"], t), t)
        c0 = time.perf_counter()
        core.tick(t)
        core_times.append(time.perf_counter() - c0)

    loop = RateLoop(args.rate, tick_world, spin=0.0001)
    sys.setswitchinterval(1e-4)  # the worker thread hands the GIL back to the loop quickly
    hogs = _start_hogs(load)
    rt = None
    try:
        if args.realtime:
            from slave.realtime import lock_holders, make_realtime
            rt = make_realtime(helpers=lock_holders())  # the drivers' threads too (--hardware)
            for problem in rt.problems:
                print(f"bench/loop: --realtime: {problem}", file=sys.stderr, flush=True)
        print(f"bench/loop: running {args.duration} s at {args.rate} Hz, {load} CPU-bound processes beside it, "
              f"load average {os.getloadavg()[0]:.2f}", file=sys.stderr, flush=True)
        stats, steal_ms = _run_counting_steal(loop, args.duration)
    finally:
        _stop_hogs(hogs)
        core.close()
        if bench is not None:
            for dev in (core.actuator, core.tracker, core.force_sensor):
                if dev is not None:
                    dev.close()
            stop_process(bench)
    out = stats.to_dict()
    out["tick_work_p99_us"] = out.pop("work_p99_us")
    ct = np.asarray(core_times) * 1e6
    out["work_p99_us"] = float(np.percentile(ct, 99)) if ct.size else None
    out["work_p50_us"] = float(np.percentile(ct, 50)) if ct.size else None
    # a skipped deadline is the whole tick's (the simulated bench's integration runs in it too,
    # in process) or the machine's; this counts the ticks the slave's own work alone overran
    out["work_over_period"] = int(np.count_nonzero(ct > 1e6 / args.rate))
    out["steal_ms"] = steal_ms
    out["duration_s"] = args.duration
    out["frame_worker"] = args.worker
    out["realtime"] = rt.to_dict() if rt is not None else None
    out["load_processes"] = load
    out["hardware"] = bool(args.hardware)
    out["devices_realtime"] = devices_rr
    out["cpus_pinned"] = pinned
    out["load_average_1min"] = os.getloadavg()[0]
    st = core.state
    out["faults"] = list(st.faults) if st is not None else []
    out["mode"] = st.mode if st is not None else None  # what the loop was doing at the end
    out["contact"] = bool(st.contact) if st is not None else None
    out["force_estimate_gf"] = st.force_estimate / GF if st is not None and st.force_estimate is not None else None
    _bench.emit(out, args.json)
    return 0


def _hardware_slave(args):
    """(the emulated bench's process, a SlaveCore on the drivers of ``catheter-slave run``)."""
    import argparse
    import math
    import tempfile
    from pathlib import Path

    from shared.calibration import load_calibration
    from sim.commands.demo import HARDWARE_LIMITS, STAGE_TIMEOUT_S, hardware_calibration, start_bench
    from sim.scenarios.setup import default_bench
    from slave.commands.run import build_hardware
    from slave.config import SlaveConfig, with_overrides
    from slave.core import SlaveCore

    tmp = Path(tempfile.mkdtemp(prefix="bench-loop-"))
    calibration = load_calibration(hardware_calibration("auto", tmp / "calibration.json"))
    devices_rt = args.realtime and _set_policy("SCHED_RR", BENCH_PRIORITY)  # inherited by the bench process
    try:
        bench, endpoints = start_bench(argparse.Namespace(tissue_freq_hz=1.0, tissue_amplitude_mm=2.0,
                                                          tissue_resp_mm=0.0, seed=0, bench="default"), tmp)
    finally:
        if devices_rt:
            _set_policy("SCHED_OTHER", 0)
    if args.realtime and not devices_rt:
        print("bench/loop: --hardware: the emulated bench could not be given SCHED_RR; it runs time-shared",
              file=sys.stderr, flush=True)
    try:
        setup = default_bench()
        nx, ny = setup.tissue.normal
        cfg = with_overrides(SlaveConfig(), {"feedback": "estimated", "rate_hz": args.rate,
                                             "estimation.contact_direction": math.atan2(ny, nx), **HARDWARE_LIMITS})
        cam = endpoints["camera_calibration"]
        drivers = argparse.Namespace(
            zaber_binary=None, zaber_ascii=endpoints["links"]["zaber_ascii"], microstep_um=0.1905, stage_poll_hz=50.0,
            stage_timeout_s=STAGE_TIMEOUT_S, netft=endpoints["netft"], camera=endpoints["camera"],
            mm_per_px=cam["mm_per_px"], base_px=[float(v) for v in cam["base_px"]],
            camera_latency_s=endpoints["camera_latency_s"], tip_offset_mm=(setup.catheter.tip_length - setup.catheter.marker_offsets[1]) * 1e3, centerline=False)
        actuator, tracker, sensor = build_hardware(drivers, cfg)
        sensor.bias()
        worker = False if args.worker == "inline" else args.worker
        return bench, SlaveCore(actuator, tracker, force_sensor=sensor, calibration=calibration, config=cfg,
                                frame_worker=worker)
    except BaseException:
        stop_process(bench)
        raise


BENCH_PRIORITY = 40
"""SCHED_RR priority of the emulated bench with ``--hardware --realtime`` (below the control
thread's ``slave.realtime.DEFAULT_PRIORITY``)."""


def _pin_apart(bench_pid: int) -> dict | None:
    """Give the emulated bench's process the last CPU and this process's threads the others,
    as real devices have processors of their own; {"bench": [...], "slave": [...]}, or None
    where the system cannot (one CPU, no affinity calls). The worker processes stay where they
    are, and so do the CPU-bound neighbours."""
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if len(cpus) < 2:
        return None
    bench_cpus, slave_cpus = {cpus[-1]}, set(cpus[:-1])
    try:
        for pid, mask in ((bench_pid, bench_cpus), (os.getpid(), slave_cpus)):
            for tid in os.listdir(f"/proc/{pid}/task"):
                os.sched_setaffinity(int(tid), mask)
    except OSError as exc:
        print(f"bench/loop: --hardware: could not pin the bench and the slave apart: {exc}", file=sys.stderr, flush=True)
        return None
    return {"bench": sorted(bench_cpus), "slave": sorted(slave_cpus)}


def _set_policy(policy: str, priority: int) -> bool:
    """Set this thread's scheduling policy; False where the system refuses it."""
    try:
        os.sched_setscheduler(0, getattr(os, policy), os.sched_param(priority))
        return True
    except (AttributeError, OSError):
        return False


def _steal_s() -> float | None:
    """CPU time the hypervisor has stolen from this machine since boot, s (all CPUs, from the
    ``steal`` column of ``/proc/stat``); None where the system does not say."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _run_counting_steal(loop: RateLoop, duration: float):
    """``loop.run(duration)``: (its LoopStats, the CPU time the hypervisor took meanwhile in ms, or None)."""
    before = _steal_s()
    stats = loop.run(duration=duration)
    after = _steal_s()
    return stats, None if before is None or after is None else (after - before) * 1e3


def _start_hogs(n: int) -> list[subprocess.Popen]:
    """``n`` CPU-bound neighbour processes."""
    return [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(n)]


def _stop_hogs(hogs: list[subprocess.Popen]) -> None:
    for h in hogs:
        h.kill()
        h.wait()


def _bare(args, load: int) -> int:
    """A RateLoop with an empty tick, under the same scheduling and load."""
    loop = RateLoop(args.rate, lambda now: None, spin=0.0001)
    hogs = _start_hogs(load)
    rt = None
    try:
        if args.realtime:
            from slave.realtime import make_realtime
            rt = make_realtime()
        stats, steal_ms = _run_counting_steal(loop, args.duration)
    finally:
        _stop_hogs(hogs)
    out = stats.to_dict()
    out.update(duration_s=args.duration, frame_worker=None, bare=True, load_processes=load,
               realtime=rt.to_dict() if rt is not None else None, load_average_1min=os.getloadavg()[0],
               steal_ms=steal_ms)
    _bench.emit(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
