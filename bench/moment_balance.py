"""Ground truth in the rod's stick-slip/buckling region: presses of an almost straight tip
(knob 12 mm) against a wall tilted up to 25° from its axis, every rod solve's recorded state
checked against its moment balance.

For each press (a calibration session's loaded sample: the wall moves in along its normal
until it is ``penetration`` past the free tip), the bench is stepped one rod solve at a time
and each recorded in-contact state is checked: the bending moment EI(Δθ_j − α_j)/cell_j at
every joint against the moment of the contact force about it, relative to the largest such
moment. Prints the worst imbalance, the rod solves retried / recovered / failed (flagged) and
the presses whose final state is flagged, for the default catheter and ``catheter2``.

    python bench/moment_balance.py --json [--presses N] [--seed S]
"""
from __future__ import annotations

import argparse
import math
import sys

import _bench  # noqa: F401  (import path)
import numpy as np

from shared.units import GF
from sim.calibration_session import FAR_WALL, SessionPlan, _Approach
from sim.config import load_bench, with_overrides
from sim.world import World
from tests._moment_balance import moment_imbalance


def press(cfg, handle: float, angle: float, pen: float, seed: int, plan: SessionPlan) -> dict:
    tip0 = np.array(World(with_overrides(cfg, FAR_WALL), seed=seed, handle0=handle).truth().tip)
    back = tip0[2] + math.pi + angle
    nrm = np.array([math.cos(back), math.sin(back)])
    wall = with_overrides(cfg, {"tissue.point": (tip0[:2] + pen * nrm).tolist(), "tissue.normal": nrm.tolist()})
    t0 = 0.15
    world = World(wall, seed=seed, handle0=handle, motion=_Approach(-(pen + 5e-3), t0, t0 + plan.approach_s))
    period = cfg.sim.rod_period_s
    end = t0 + plan.approach_s + plan.hold_s + plan.force_average_s
    worst, peak, flagged = 0.0, 0.0, 0
    for k in range(1, int(round(end / period)) + 1):
        world.advance(k * period)
        tr = world.truth()
        flagged += not tr.converged
        peak = max(peak, tr.force_magnitude)
        if tr.in_contact:
            worst = max(worst, moment_imbalance(tr, cfg.catheter))
    return {"worst": worst, "peak_gf": peak / GF, "flagged": flagged, "final_flagged": not world.truth().converged,
            **world.solve_stats}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--presses", type=int, default=60, help="presses per catheter (default 60)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    plan = SessionPlan()
    out = {}
    for name in ("default", "catheter2"):
        cfg = with_overrides(load_bench(name), {"sim.step_s": plan.step_s, "sim.rod_period_s": 2 * plan.step_s})
        rng = np.random.default_rng(args.seed)
        rows = []
        for k in range(args.presses):
            angle = math.radians(rng.uniform(-25.0, 0.0))
            pen = 1e-3 * rng.uniform(4.0, 12.0)
            rows.append(press(cfg, 0.012, angle, pen, 1000 + k, plan))
            print(f"\r{name}: press {k + 1}/{args.presses}   ", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        out[name] = {"presses": len(rows), "worst_moment_imbalance": max(r["worst"] for r in rows),
                     "peak_force_gf_max": max(r["peak_gf"] for r in rows),
                     "rod_solves": sum(r["solves"] for r in rows),
                     "rod_solves_retried": sum(r["retried"] for r in rows),
                     "rod_solves_recovered": sum(r["recovered"] for r in rows),
                     "rod_solves_failed": sum(r["failed"] for r in rows),
                     "flagged_states": sum(r["flagged"] for r in rows),
                     "presses_final_state_flagged": sum(r["final_flagged"] for r in rows)}
    _bench.emit(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
