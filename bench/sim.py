"""Speed of the simulated bench: rod static solve and real-time factor of :class:`sim.world.World`.

    python bench/sim.py --json [--seconds S] [--rounds N]

* ``static_solve_warm_ms``: median time of one rod equilibrium in contact with the tissue,
  warm-started from the previous solution while the knob moves (the World's 2 ms rod step),
  with the Newton iterations it took; ``static_solve_cold_ms`` from the rest shape.
* ``rtf_*``: simulated seconds per wall-clock second of ``World.advance`` with the tip pressing
  on a tissue that moves sinusoidally (5 mm, 0.5 Hz) while the knob sweeps: without rendering,
  with a rendered camera frame every 1/30 s (``World.render``), and with the rendered camera
  twin (``vision=True``: ``World.camera`` renders each exposure; no vision in the plant).

``*_cpu`` divide by the process's CPU time instead of wall-clock time: the figure for one
free core on a loaded machine. Medians over rounds; OpenCV held to one thread. Quote ratios
within one run (shared machines).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import _bench  # first: import path (this file's name must not shadow the sim package)
import numpy as np

from sim.config import load_bench_config
from sim.tissue import Sinusoid
from sim.world import World, build_chain, build_rod, tissue_across_tip_path


def _solve_times(cfg, rounds: int) -> dict:
    rod = build_rod(cfg)
    from sim.contact import WallContact
    wall = WallContact(cfg.tissue)
    warm, iters, cold = [], [], []
    for _ in range(rounds):
        chain = build_chain(cfg, rod, d0=0.018)
        wall = WallContact(cfg.tissue)
        wall.begin(0.0, cfg.sim.rod_period_s)
        t0 = time.perf_counter()
        sol = rod.solve(chain.alpha(), wall.load, slip0=float(chain.slip0))
        cold.append(time.perf_counter() - t0)
        wall.commit(sol.tip[:2])
        per = []
        for k in range(200):
            chain.step(0.018 + 2e-6 * k, cfg.sim.rod_period_s)   # knob creeping at 1 mm/s
            wall.begin(0.0, cfg.sim.rod_period_s)
            t0 = time.perf_counter()
            sol = rod.solve(chain.alpha(), wall.load, q0=sol.q, slip0=float(chain.slip0))
            per.append(time.perf_counter() - t0)
            iters.append(sol.iterations)
            wall.commit(sol.tip[:2])
        warm.append(statistics.median(per))
    return {"static_solve_warm_ms": 1e3 * statistics.median(warm),
            "static_solve_cold_ms": 1e3 * statistics.median(cold),
            "newton_iterations_warm_median": float(np.median(iters)),
            "in_contact": bool(wall.commit(sol.tip[:2]).in_contact)}


def _rtf(cfg, seconds: float, render: bool, vision: bool) -> tuple[float, float, dict]:
    w = World(cfg, seed=0, motion=Sinusoid(amplitude=0.005, freq_hz=0.5), vision=vision, handle0=0.017)
    w.advance(0.2)
    frame = 1.0 / cfg.camera.fps
    t_start = w.t
    t0, c0 = time.perf_counter(), time.process_time()
    k = 0
    while w.t < t_start + seconds - 1e-9:
        k += 1
        w.actuator.command(0.017 + 0.003 * np.sin(2 * np.pi * 0.3 * w.t), 0.02)
        w.advance(t_start + k * frame)
        if render:
            w.render()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return (w.t - t_start) / wall, (w.t - t_start) / cpu, dict(w.solve_stats)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per RTF round")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    try:
        import cv2
        cv2.setNumThreads(1)
    except ImportError:
        pass
    base = load_bench_config()
    cfg = tissue_across_tip_path(base, 0.015, 0.0)
    out = _solve_times(cfg, args.rounds)
    for name, render, vision in (("rtf_no_render", False, False), ("rtf_render_30fps", True, False),
                                 ("rtf_vision_tracker", False, True)):
        vals, cpus, stats = [], [], {}
        for _ in range(args.rounds):
            v, c, stats = _rtf(cfg, args.seconds, render, vision)
            vals.append(v)
            cpus.append(c)
        out[name] = statistics.median(vals)
        out[name + "_cpu"] = statistics.median(cpus)
        if name == "rtf_no_render":
            out["newton_share_of_rod_solves"] = stats["newton_solves"] / max(stats["solves"], 1)
            out["rod_solves_retried"] = stats["retried"]
            out["rod_solves_failed"] = stats["failed"]
    out["rod_period_ms"] = cfg.sim.rod_period_s * 1e3
    out["targets"] = {"static_solve_warm_ms": 0.5, "rtf_no_render": 10.0, "rtf_render_30fps": 3.0}
    _bench.emit(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
