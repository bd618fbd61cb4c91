"""``free-sweep``: fast knob motion in free space; the slave must never flag contact.

The master drives the handle directly (mode ``handle``) back and forth over the bending range
``low_mm``-``high_mm`` in straight sweeps whose speed cycles through ``speeds_mm_s`` (10-20 mm/s
by default, the clinician's quick deflections), with the wall far out of reach. Every contact the
slave flags is a false one. Metrics: ``false_contact_frac`` (share of the recorded time with
contact flagged), ``false_contact_episodes`` (separate flagged stretches), ``max_force_est_gf``
(largest force the slave estimated), ``sweeps``.
"""
from __future__ import annotations

import numpy as np

from shared.contract.targets import CommandKind, Mode
from shared.units import GF, MM
from sim.config import with_overrides
from sim.scenarios import metrics as M
from sim.scenarios.runner import ClosedLoop
from sim.scenarios.setup import bench_with_wall, build_slave, default_bench
from sim.world import World

DEFAULTS = {"duration_s": 60.0, "seed": 0, "vision": False, "sensors": "camera", "feedback": "estimated",
            "low_mm": 6.0, "high_mm": 20.0, "speeds_mm_s": "10,15,20", "hold_s": 1.0}


def sweep_profile(low: float, high: float, speeds: list[float], t0: float):
    """Handle (m) against time: from ``low`` up to ``high`` and back, each leg at the next speed
    of ``speeds`` (m/s), cycling; ``t0``: when the first leg starts."""
    legs = []
    t, up, k = t0, True, 0
    while t < t0 + 1e4 and len(legs) < 100000:
        v = speeds[k % len(speeds)]
        dur = (high - low) / v
        legs.append((t, dur, up))
        t, up, k = t + dur, not up, k + 1
        if t > t0 + 3600:
            break
    starts = np.array([leg[0] for leg in legs])

    def handle(t: float) -> float:
        if t <= t0:
            return low
        i = int(np.searchsorted(starts, t, side="right") - 1)
        ts, dur, up_leg = legs[i]
        frac = min(max((t - ts) / dur, 0.0), 1.0)
        return low + (high - low) * (frac if up_leg else 1.0 - frac)
    return handle


def run(settings: dict, bench_overrides: dict, slave_overrides: dict, verbose: bool = False) -> dict:
    s = settings
    try:
        speeds = [float(v) * MM for v in str(s["speeds_mm_s"]).split(",")]
    except ValueError:
        raise ValueError(f"--set speeds_mm_s={s['speeds_mm_s']}: expected comma-separated mm/s") from None
    if not speeds or min(speeds) <= 0 or not 0 <= s["low_mm"] < s["high_mm"] <= 21.0:
        raise ValueError("--set speeds_mm_s must be positive, 0 <= low_mm < high_mm <= 21")
    cfg = bench_with_wall(default_bench(), 0.5)  # wall out of reach: free space
    if bench_overrides:
        cfg = with_overrides(cfg, bench_overrides)
    world = World(cfg, seed=s["seed"], vision=s["vision"], handle0=s["low_mm"] * MM)
    overrides = {"limits.speed_max": max(20.0 * MM, max(speeds) * 1.05), **slave_overrides}
    core = build_slave(world, cfg, feedback=s["feedback"], overrides=overrides, verbose=verbose,
                       sensors=s["sensors"])
    loop = ClosedLoop(world, core, verbose=verbose)
    loop.command(CommandKind.ENABLE)
    handle = sweep_profile(s["low_mm"] * MM, s["high_mm"] * MM, speeds, s["hold_s"])
    loop.run(s["duration_s"], lambda t: (Mode.HANDLE, handle(t), False), "sweep")
    rec = loop.record()
    ev = rec.window(s["hold_s"])
    flagged = ev["contact_est"] > 0.5
    out = M.empty()
    out["false_contact_frac"] = float(np.mean(flagged)) if flagged.size else None
    out["false_contact_episodes"] = int(np.count_nonzero(np.diff(np.concatenate([[0], flagged.astype(int)])) == 1))
    est = ev["force_est"]
    out["max_force_est_gf"] = float(np.nanmax(est)) / GF if np.isfinite(est).any() else 0.0
    out["true_contact_frac"] = float(np.mean(ev["in_contact"] > 0.5))
    out["sweeps"] = int((s["duration_s"] - s["hold_s"]) / np.mean([(s["high_mm"] - s["low_mm"]) * MM / v for v in speeds]))
    out["faults"] = rec.faults
    return {k: (M.finite_or_none(v) if isinstance(v, float) else v) for k, v in out.items()}
