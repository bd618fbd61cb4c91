"""Ground truth never silently wrong: a rod solve that finds no equilibrium is retried and, if
it still fails, flagged and counted, and the recorded state stays the last converged one.

The bench is driven where it happens: an almost straight tip (knob 12 mm) pressed by a wall
tilted past the friction angle from its axis, 50-90 gf, where the contact switches between
stick and slip near the rod's buckling load. The check is the rod's moment balance written from
its recorded state in ``tests/_moment_balance.py`` (not the rod's own residual): the bending
moment EI·(θ' − κ₀) at every joint equals the moment of the contact force about that joint, M_j = (P − X_j) × F.
"""
import math

import numpy as np
import pytest

from sim.calibration_session import PressCounts, SessionPlan, loaded_sample, press
from sim.config import load_bench_config, with_overrides
from sim.rod import Rod, dead_load
from sim.world import World

from _moment_balance import moment_imbalance

PLAN = SessionPlan()


def _bench():
    return with_overrides(load_bench_config(), {"sim.step_s": PLAN.step_s, "sim.rod_period_s": 2 * PLAN.step_s})


def _press_world(cfg, handle, wall_angle_deg, pen, seed):
    """The loaded-sample bench of a calibration session, stepped here one rod solve at a time."""
    from sim.calibration_session import FAR_WALL, _Approach
    free = World(with_overrides(cfg, FAR_WALL), seed=seed, handle0=handle)
    tip0 = np.array(free.truth().tip)
    back = tip0[2] + math.pi + math.radians(wall_angle_deg)
    n = np.array([math.cos(back), math.sin(back)])
    wall = with_overrides(cfg, {"tissue.point": (tip0[:2] + pen * n).tolist(), "tissue.normal": n.tolist()})
    return World(wall, seed=seed, handle0=handle, motion=_Approach(-(pen + 5e-3), 0.15, 0.4))


@pytest.mark.parametrize("wall_angle_deg,pen_mm", [(-21.0, 11.76), (-21.1, 7.09)])
def test_every_recorded_state_keeps_the_moment_balance_in_the_buckling_region(wall_angle_deg, pen_mm):
    cfg = _bench()
    world = _press_world(cfg, 0.012, wall_angle_deg, pen_mm * 1e-3, seed=1014)
    period = cfg.sim.rod_period_s
    worst, flagged, peak = 0.0, 0, 0.0
    for k in range(1, int(round(0.8 / period)) + 1):
        world.advance(k * period)
        tr = world.truth()
        flagged += not tr.converged
        peak = max(peak, tr.force_magnitude)
        if tr.in_contact:
            worst = max(worst, moment_imbalance(tr, cfg.catheter))
    stats = world.solve_stats
    assert peak / 9.80665e-3 > 45.0                       # the press reached the region
    assert stats["retried"] >= 1                          # and a solve there needed a retry
    assert worst <= 0.01
    assert flagged == stats["failed"]                     # every failure flagged, none unflagged
    assert stats["retried"] == stats["recovered"] + stats["failed"]


def test_a_calibration_press_without_equilibrium_is_done_again_less_deep():
    cfg = _bench()
    counts = PressCounts()
    first = loaded_sample(cfg, 0.012, math.radians(-21.0), 11.76e-3, PLAN, 1014)[1]
    assert not first["converged"] and first["rod_solves_failed"] > 0
    sample, truth, _, _ = press(cfg, 0.012, math.radians(-21.0), 11.76e-3, PLAN, 1014, counts)
    assert truth["converged"]
    assert counts.redone_unconverged >= 1 and counts.rod_solves_failed >= first["rod_solves_failed"]
    # the recorded force is the equilibrium's: the sensor agrees with the truth
    assert np.allclose(sample["force"], truth["force"], atol=2e-3)


def test_damped_newton_finds_the_same_equilibrium_as_plain_newton():
    rod = Rod(0.065, 2e-3, 40, tip_length=0.015, base_rot_stiffness=0.2, base_slip_stiffness=300.0)
    alpha = np.full(41, 0.02)
    plain = rod.solve(alpha, dead_load(0.1, -0.3), slip0=-0.001)
    damped = rod.solve(alpha, dead_load(0.1, -0.3), slip0=-0.001, line_search=True)
    assert plain.converged and damped.converged
    assert np.allclose(plain.q, damped.q, atol=1e-9)
