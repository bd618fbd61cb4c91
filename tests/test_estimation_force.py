"""Sensorless force estimation and contact detection against the simulated bench's truth.

The catheter model comes from the bench's calibration file (a session recorded through the
bench's sensors and fitted by ``catheter-slave calibrate``'s code, ``sim.scenarios.calibration``;
cached), never from the simulator's parameters; the reference is the World's ground-truth
contact force.
"""
import math

import numpy as np
import pytest

from shared.contract.targets import CommandKind, Mode
from shared.units import GF
from sim.scenarios.runner import ClosedLoop
from sim.scenarios.setup import bench_with_wall, build_slave, calibration_for, default_bench
from sim.world import World


@pytest.fixture(scope="module")
def bench():
    cfg = bench_with_wall(default_bench(), 0.026)
    return cfg, calibration_for(cfg, verbose=False)


def test_calibration_is_fitted_from_bench_data(bench):
    cfg, cal = bench
    assert cal.source.startswith("catheter-slave calibrate") and not cal.missing
    # tip-tissue friction from the lean of the measured force, against the simulator's truth
    assert cal.wall_friction == pytest.approx(cfg.tissue.friction, rel=0.15)
    assert len(cal.free_tip.phi_free) >= 8
    assert max(b.report.rmse for b in (cal.handle_map.push, cal.handle_map.pull)) < math.radians(2.5)
    assert cal.response.lag_s > 0 and 0 < cal.response.creep_frac < 1
    assert cal.delay.freqs_hz[0] == 0.1 and cal.delay.freqs_hz[-1] >= 1.0


@pytest.mark.parametrize("seed", [3, 4, 7])
def test_contact_is_detected_early_and_never_in_free_space(bench, seed):
    cfg, bc = bench
    world = World(cfg, seed=seed, handle0=0.014)
    world.force_sensor.bias()
    core = build_slave(world, cfg, calibration=bc)
    loop = ClosedLoop(world, core)
    loop.command(CommandKind.ENABLE)
    loop.run(1.0, lambda t: (Mode.HOLD, 0.0, False))
    # creep the knob up at 0.5 mm/s until the slave flags contact
    h0 = 0.014
    flagged_force = None
    for k in range(4000):
        loop.run(0.01, lambda t, k=k: (Mode.HANDLE, min(h0 + 0.0005 * (k * 0.01), 0.021), False))
        if core.state.contact:
            assert world.truth().in_contact  # no false contact in free space
            flagged_force = world.truth().force_magnitude
            break
    assert flagged_force is not None
    assert flagged_force <= 1.0 * GF  # thesis ch. 4: contact detected below 1 gf


@pytest.mark.parametrize("handle_mm", [17.5, 18.5])
def test_static_estimate_matches_the_true_force(bench, handle_mm):
    cfg, bc = bench
    world = World(cfg, seed=4, handle0=0.014)
    world.force_sensor.bias()
    core = build_slave(world, cfg, calibration=bc)
    loop = ClosedLoop(world, core)
    loop.command(CommandKind.ENABLE)
    loop.run(6.0, lambda t: (Mode.HANDLE, handle_mm * 1e-3, False))
    ests, trues = [], []
    for _ in range(30):
        loop.run(0.05, lambda t: (Mode.HANDLE, handle_mm * 1e-3, False))
        ests.append(core.state.force_estimate)
        trues.append(world.truth().force_magnitude)
    assert np.mean(trues) > 5 * GF  # really pressing
    assert abs(np.mean(ests) - np.mean(trues)) < 1.5 * GF


def test_position_channel_stays_quiet_on_a_free_space_push(bench):
    """Slow push in free space (wall out of reach): the position channel listens (quasi-static
    push) but never flags; its residual stays near the baseline."""
    cfg, bc = bench
    free = bench_with_wall(cfg, 0.5)
    for seed in (0, 5):
        world = World(free, seed=seed, handle0=0.014)
        core = build_slave(world, free, calibration=bc)
        loop = ClosedLoop(world, core)
        loop.command(CommandKind.ENABLE)
        loop.run(1.0, lambda t: (Mode.HOLD, 0.0, False))
        listened = 0
        for k in range(500):
            loop.run(0.01, lambda t, k=k: (Mode.HANDLE, 0.014 + 0.0005 * k * 0.01, False))
            ch = core.force_estimator._pos
            listened += ch.baseline is not None and ch.count >= core.config.estimation.position_warmup_frames
            assert not ch.contact
        assert listened > 100


def test_friction_cone_direction_follows_the_sliding(bench):
    """The estimate's force direction leans by atan μ against the tip's travel along the wall,
    and stays where the slide left it while the tip sticks."""
    from slave.devices import TipObservation
    from slave.estimation.force import ForceEstimator
    from dataclasses import replace
    cfg, cal = bench
    est = ForceEstimator(replace(cal, wall_friction=0.3))
    lean, normal = math.atan(0.3), math.radians(-90.0)
    rng = np.random.default_rng(3)
    sigma = est.config.tip_position_sigma

    def frames(t0, x0, speed, n):  # 30 fps, the tip moving along the wall (x for a -90° normal), camera noise
        return [(t0 + k / 30.0, x0 + speed * k / 30.0 + rng.normal(0.0, sigma)) for k in range(n)]

    def directions(seq):
        return [est.force_direction(TipObservation(stamp=t, tip=(x, 0.03, 0.7))) for t, x in seq]

    assert directions(frames(0.0, 0.060, 0.0, 1))[0] == pytest.approx(normal)
    # slides +x at 10 mm/s: friction pushes it back, -x, on the cone's edge
    d = directions(frames(1 / 30, 0.060, 0.010, 30))
    assert d[-10:] == pytest.approx([normal - lean] * 10)
    # sticks: the camera's noise (here at the filter's full assumed σ) moves the state inside
    # the cone, never to its other edge (s = -1), and on average it stays on the slide's side
    d = np.array(directions(frames(31 / 30, 0.070, 0.0, 60)))
    s = (normal - d) / lean  # tan(atan(0.3 s)) = 0.3 s, to first order
    assert np.all(s > -0.75) and np.mean(s) > 0.3
    # slides back, -x: the other edge within a few frames
    d = directions(frames(91 / 30, 0.070, -0.010, 30))
    assert d[-20:] == pytest.approx([normal + lean] * 20)

def test_the_wire_drag_makes_the_model_read_the_true_force_while_the_knob_moves(bench):
    """The bench's wire drags in its lumen (rate dependent, unlike the branches' friction): the
    calibration's drag, fitted on the free-space frequency sweep, against the simulator's truth
    on the wall while the knob swings 2 mm at 1 Hz: the model given the true tip angle, free
    angle, force direction, knob and free-angle rate reads the true force closer with the
    drag's shift of the free configuration than without it."""
    cfg, cal = bench
    from slave.estimation.model import CatheterModel
    assert cal.prb.drag is not None and cal.prb.drag[0] > 0 > cal.prb.drag[2]   # pulling moves the bend baseward
    model = CatheterModel(cal)
    world = World(cfg, seed=5, handle0=0.014)
    world.command_stage(0.0185)
    world.advance(world.t + 4.0)
    t0, rows = world.t, []
    for k in range(1, 301):
        t = t0 + 0.01 * k
        world.command_stage(0.0185 + 0.002 * math.sin(2 * math.pi * (t - t0)))
        world.advance(t)
        tr = world.truth()
        rows.append((t, tr.force_magnitude, math.atan2(tr.contact_force[1], tr.contact_force[0]), tr.tip[2],
                     tr.free_tip_angle, tr.handle))
    r = np.array(rows)
    rate = np.gradient(r[:, 4], r[:, 0])
    assert r[:, 1].min() > 5 * GF and np.abs(rate).max() > math.radians(30.0)   # pressed throughout, and fast
    with_drag = np.array([model.force(p, pf, d, h, w) for _, _, d, p, pf, h, w in np.column_stack([r, rate])]) - r[:, 1]
    without = np.array([model.force(p, pf, d, h) for _, _, d, p, pf, h in r]) - r[:, 1]
    assert np.sqrt(np.mean(with_drag ** 2)) < 0.8 * np.sqrt(np.mean(without ** 2))
    assert np.abs(with_drag).max() < 0.7 * np.abs(without).max()


def test_the_friction_play_is_the_stick_range_where_the_camera_resolves_it():
    """``friction_stick_range`` is the play's least half-width: a camera good to 0.02 mm turns
    the friction across the cone over the tissue's stick range (0.15 mm back from a slide puts
    it midway), not over three of its own σ; a noisy camera's play stays 3 σ of its position."""
    from slave.estimation.friction import WallSlide, play_half_width
    assert play_half_width(0.15e-3, 3.0, (0.02e-3) ** 2) == pytest.approx(0.15e-3)
    assert play_half_width(0.15e-3, 3.0, (0.1e-3) ** 2) == pytest.approx(0.3e-3)
    rng = np.random.default_rng(5)
    ws = WallSlide(0.02e-3, 0.1, 3.0, 0.15e-3)
    t, x = 0.0, 0.060
    for _ in range(30):                     # slides +x at 10 mm/s: s = +1
        t, x = t + 1 / 30, x + 0.010 / 30
        s = ws.update(t, x + rng.normal(0.0, 0.02e-3))
    assert s == pytest.approx(1.0)
    for _ in range(15):                     # turns back 0.15 mm, then sticks there
        t, x = t + 1 / 30, x - 0.15e-3 / 15
        ws.update(t, x + rng.normal(0.0, 0.02e-3))
    held = [ws.update(t + k / 30, x + rng.normal(0.0, 0.02e-3)) for k in range(1, 31)]
    assert abs(np.mean(held)) < 0.25 and np.all(np.abs(held) < 0.6)
