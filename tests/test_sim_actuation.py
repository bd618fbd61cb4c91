"""Stage limits, the pull-wire chain and the static free-space map (thesis §6.3.1, eq 3.12 shape)."""
import numpy as np
import pytest
from scipy.optimize import curve_fit

from sim.actuation import (WireChain, curvature_profile, free_angle_deg, joint_weights, stage_step,
                            stage_step_scalar)
from sim.config import BenchConfig, load_bench_config
from sim.experiments import static_sweep
from sim.world import build_chain, build_rod


def test_stage_respects_speed_and_acceleration_limits_and_stops_on_target():
    dt, vmax, amax = 0.001, 0.02, 0.2
    pos, vel = np.float64(0.0), np.float64(0.0)
    trace = []
    for _ in range(2000):
        pos, vel = stage_step(pos, vel, np.float64(0.021), np.float64(vmax), amax, dt)
        trace.append((float(pos), float(vel)))
    p = np.array(trace)
    speed = np.diff(np.concatenate([[0.0], p[:, 0]])) / dt
    assert np.max(speed) <= vmax * (1 + 1e-9)
    dv = np.abs(np.diff(p[:, 1]))
    assert np.max(dv[p[1:, 1] != 0]) <= amax * dt * (1 + 1e-9)
    assert np.max(dv) <= 2 * amax * dt * (1 + 1e-9)      # the final stop on target
    assert np.max(p[:, 0]) <= 0.021 + 1e-15               # no overshoot
    assert p[-1, 0] == pytest.approx(0.021) and p[-1, 1] == 0.0
    t_arrive = np.argmax(p[:, 0] >= 0.021 - 1e-12) * dt
    assert t_arrive >= 0.021 / vmax                        # cannot beat the speed limit


def test_scalar_stage_step_follows_the_same_law_as_the_batched_one():
    rng = np.random.default_rng(0)
    for _ in range(500):
        pos, target = rng.uniform(0, 0.021, 2)
        vel = rng.uniform(-0.02, 0.02)
        if rng.random() < 0.2:
            target = pos + rng.uniform(-1e-6, 1e-6)
        a = stage_step(np.float64(pos), np.float64(vel), np.float64(target), np.float64(0.02), 0.2, 0.001)
        b = stage_step_scalar(pos, vel, target, 0.02, 0.2, 0.001)
        assert np.allclose(a, b, rtol=0, atol=1e-15)


def test_curvature_profile_follows_chapter_5():
    cath = BenchConfig().catheter
    s = np.array([0.0, 0.005, 0.01, 0.02, 0.04, 0.06, 0.065])
    prof = curvature_profile(s, cath)
    assert prof[0] == 0.0 and prof[-1] == 0.0
    assert prof[1] < prof[2] < prof[3]
    assert prof[3] == prof[4] == prof[5] == 1.0


def test_free_shape_curvature_is_zero_at_base_constant_in_middle_zero_on_rigid_tip():
    cfg = load_bench_config()
    rod = build_rod(cfg)
    chain = build_chain(cfg, rod, d0=0.018)
    q = rod.free_angles(chain.alpha())
    theta = q[2:-1]                                       # flexible segments
    kappa = np.diff(theta) / rod.h                        # at interior joints
    s = rod.s_joint[1:-1]
    plateau = kappa[(s > 0.025) & (s < 0.055)]
    assert kappa[0] < 0.15 * plateau.mean()
    # ~constant: the distal joints trail by their larger play and the wire's capstan friction
    # lowers the distal tension while pulling, so allow a moderate slope
    assert np.ptp(plateau) < 0.4 * plateau.mean()
    assert abs(q[-1] - q[-2]) < 0.02 * q[-1]              # the rigid tip continues the end tangent


def test_chain_settles_to_the_knob_and_shows_backlash():
    cfg = BenchConfig()
    rod = build_rod(cfg)
    w = joint_weights(rod.s_joint, rod.cell, cfg.catheter)
    chain = WireChain(cfg.actuation, rod.s_joint, w, cfg.catheter.flex_length, d0=0.0)
    for _ in range(3000):
        chain.step(0.015, 0.01)
    assert float(chain.wire) == pytest.approx(0.015, abs=1e-7)
    assert np.allclose(chain.u, 0.015 - chain.half_play, atol=1e-7)   # pushed: drive trails by the play
    push_angle = float(chain.free_tip_angle())
    for _ in range(3000):
        chain.step(0.021, 0.01)
    for _ in range(3000):
        chain.step(0.015, 0.01)
    assert np.allclose(chain.u, 0.015 + chain.half_play, atol=1e-7)   # pulled back: leads by the play
    assert float(chain.free_tip_angle()) > push_angle


def test_free_angle_map_has_eq_3_12_form():
    act = BenchConfig().actuation
    d_mm = np.array([0.0, 4.0, 10.0])
    expect = act.map_gain_deg * ((np.maximum(d_mm - act.slack_mm, 0) + 1) ** act.map_exponent - 1)
    assert np.allclose(free_angle_deg(d_mm * 1e-3, act), expect)


@pytest.fixture(scope="module")
def sweep():
    return static_sweep(load_bench_config())


def test_static_sweep_has_the_eq_3_12_shape_with_push_pull_hysteresis(sweep):
    d = np.array(sweep["handle_mm"])
    a = np.array(sweep["tip_angle_deg"])
    push = np.array([s == "push" for s in sweep["direction"]])
    assert d[push][0] == 0.0 and d[push][-1] == 21.0 and d[~push][-1] == 0.0
    # little bending below ~8 mm, beyond 90 deg at 21 mm
    assert np.all(a[push & (d <= 8.0)] < 15.0)
    assert a[push][-1] > 90.0
    assert np.all(np.diff(a[push]) >= -1e-9)
    # a two-term power law of eq 3.12's form fits the push branch, with a convex exponent
    model = lambda x, k, b, c: k * (x + 1.0) ** b + c
    popt, _ = curve_fit(model, d[push], a[push], p0=(0.01, 3.5, 0.0), maxfev=20000)
    resid = a[push] - model(d[push], *popt)
    r2 = 1 - np.sum(resid ** 2) / np.sum((a[push] - a[push].mean()) ** 2)
    assert r2 > 0.99 and popt[1] > 2.0
    # hysteresis: pulling back gives more bending than pushing at the same knob position
    pull = dict(zip(d[~push], a[~push]))
    gaps = np.array([pull[x] - y for x, y in zip(d[push], a[push]) if x in pull])
    assert np.all(gaps >= -1e-9) and np.max(gaps) > 5.0


def test_capstan_friction_moves_bending_proximal_when_pulling_and_distal_when_releasing():
    from dataclasses import replace
    cfg = BenchConfig()
    cfg = replace(cfg, actuation=replace(cfg.actuation, wire_friction=0.4, friction_transition_mm=0.3))
    rod = build_rod(cfg)
    chain = build_chain(cfg, rod, d0=0.0)
    for _ in range(2000):                                  # pull to 18 mm and settle
        chain.step(0.018, 0.01)
    pulled = chain.alpha().copy()
    for _ in range(2000):                                  # pull on, then release back to the same angle
        chain.step(0.021, 0.01)
    while chain.free_tip_angle() > np.sum(pulled) + 1e-6:
        chain.step(float(chain.wire) - 1e-5, 0.01)
    released = chain.alpha()
    assert np.sum(released) == pytest.approx(np.sum(pulled), abs=2e-5)   # same tip angle
    half = len(pulled) // 2
    assert np.sum(pulled[:half]) > np.sum(released[:half]) + 0.02       # pulling: proximal bends more
    assert float(chain.sigma) == -1.0


def _drag_chain(drag_s: float):
    from dataclasses import replace
    cfg = BenchConfig()
    cfg = replace(cfg, actuation=replace(cfg.actuation, wire_friction=0.0, wire_drag_s=drag_s))
    rod = build_rod(cfg)
    return build_chain(cfg, rod, d0=0.015)


def _sweep_to(chain, d_end: float, speed: float, dt: float = 0.002) -> None:
    d = float(chain.wire)
    step = np.sign(d_end - d) * speed * dt
    while abs(d_end - d) > abs(step):
        d += step
        chain.step(d, dt)


def _proximal_bend(chain, drag: bool = True) -> float:
    """Bend of the proximal half, rad; ``drag=False``: same state, drag switched off."""
    from dataclasses import replace
    act = chain.act
    if not drag:
        chain.act = replace(act, wire_drag_s=0.0)
    try:
        a = chain.alpha()
    finally:
        chain.act = act
    return float(np.sum(a[: len(a) // 2]))


def test_viscous_wire_drag_is_rate_dependent_and_keeps_the_tip_angle():
    # the drag moves bending toward the base while the tip angle rises, toward the tip while
    # it falls, in proportion to the rate; the free tip angle and the settled shape are kept
    slow, fast = _drag_chain(4.0), _drag_chain(4.0)
    _sweep_to(slow, 0.018, 0.002)
    _sweep_to(fast, 0.018, 0.016)
    assert fast.phi_rate > 2 * slow.phi_rate > 0
    assert np.sum(fast.alpha()) == pytest.approx(float(fast.free_tip_angle()), rel=1e-12)
    shift_fast = _proximal_bend(fast) - _proximal_bend(fast, drag=False)
    shift_slow = _proximal_bend(slow) - _proximal_bend(slow, drag=False)
    assert shift_fast > 0.02 and shift_slow > 0                          # pulling: proximal bends more
    assert shift_fast / fast.phi_rate == pytest.approx(shift_slow / slow.phi_rate, rel=0.1)   # linear in the rate
    for _ in range(3000):                                  # settle (creep included): the drag vanishes
        fast.step(0.018, 0.01)
    assert abs(fast.phi_rate) < 1e-6
    assert _proximal_bend(fast) == pytest.approx(_proximal_bend(fast, drag=False), abs=1e-6)
    _sweep_to(fast, 0.012, 0.016)                          # releasing fast: distal bends more
    assert fast.phi_rate < 0
    assert _proximal_bend(fast) < _proximal_bend(fast, drag=False) - 0.01
    assert np.all(fast.alpha() >= 0.0)                     # the wire cannot push
