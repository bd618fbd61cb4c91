"""``angle-track``: follow a sinusoidal tip-angle trajectory in free space (thesis §6.3.3,
Fig. 6.11: 42° ± 10°; RMS error 12.71° uncompensated, 2.83° with eq 6.1).

``compensation=on``: the slave's full angle path — the actuation inverse (hysteresis branch
and creep cancellation) and eq 6.1's look-ahead over τ_d(f) with the residual gain;
``off``: the static inverse map alone (mid-branch, no look-ahead), as a plain feed-forward
controller. Metric ``rms_angle_error_deg``: true tip angle against the desired trajectory
over the last ``eval_s`` seconds."""
from __future__ import annotations

import math

import numpy as np

from shared.contract.targets import CommandKind, Mode
from sim.config import with_overrides
from sim.scenarios import metrics as M
from sim.scenarios.runner import ClosedLoop
from sim.scenarios.setup import bench_with_wall, build_slave, default_bench
from sim.world import World

DEFAULTS = {"compensation": True, "freq_hz": 0.25, "centre_deg": 42.0, "amplitude_deg": 10.0,
            "duration_s": 24.0, "eval_s": 12.0, "seed": 0, "vision": False, "handle0_mm": 15.0}


def run(settings: dict, bench_overrides: dict, slave_overrides: dict, verbose: bool = False) -> dict:
    s = settings
    if not s["duration_s"] > s["eval_s"] > 0:
        raise ValueError("--set duration_s must exceed eval_s > 0")
    cfg = bench_with_wall(default_bench(), 0.5)  # wall out of reach: free space
    if bench_overrides:
        cfg = with_overrides(cfg, bench_overrides)
    world = World(cfg, seed=s["seed"], vision=s["vision"], handle0=s["handle0_mm"] * 1e-3)
    overrides = {"angle.delay_compensation": bool(s["compensation"]), **slave_overrides}
    core = build_slave(world, cfg, overrides=overrides, verbose=verbose)
    loop = ClosedLoop(world, core, verbose=verbose)
    loop.command(CommandKind.ENABLE)
    c, a, f = math.radians(s["centre_deg"]), math.radians(s["amplitude_deg"]), s["freq_hz"]

    def desired(t):
        return c + a * math.sin(2 * math.pi * f * t)
    loop.run(s["duration_s"], lambda t: (Mode.ANGLE, desired(t), False), "angle")
    rec = loop.record()
    ev = rec.window(s["duration_s"] - s["eval_s"])
    err = ev["tip_angle"] - np.array([desired(t) for t in ev["t"]])
    out = M.empty()
    out["rms_angle_error_deg"] = math.degrees(float(np.sqrt(np.mean(err ** 2))))
    out["max_angle_error_deg"] = math.degrees(float(np.max(np.abs(err))))
    out["faults"] = rec.faults
    return {k: (M.finite_or_none(v) if isinstance(v, float) else v) for k, v in out.items()}
