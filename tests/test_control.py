"""Controllers: the actuation inverse on the simulated bench (truth free angle), the force PID's
anti-windup and convergence on an analytic plant, the compensator's sign and delay."""
import math

import numpy as np
import pytest

from shared.contract.targets import CommandKind, Mode
from shared.units import GF
from sim.scenarios.runner import ClosedLoop
from sim.scenarios.setup import bench_with_wall, build_slave, calibration_for, default_bench
from sim.world import World
from slave.config import Compensation, ForceGains
from slave.control.compensation import MotionCompensator
from slave.control.delay import DelayModel
from slave.control.force import ForceController
from slave.estimation.model import CatheterModel
from slave.estimation.tissue import TissueEstimate


@pytest.fixture(scope="module")
def free_bench():
    cfg = bench_with_wall(default_bench(), 0.5)
    return cfg, calibration_for(cfg, verbose=False)


def test_actuation_inverse_reaches_angle_steps_across_play_and_creep(free_bench):
    cfg, bc = free_bench
    world = World(cfg, seed=1, handle0=0.015)
    core = build_slave(world, cfg, calibration=bc)
    loop = ClosedLoop(world, core)
    loop.command(CommandKind.ENABLE)
    for target_deg in (40.0, 60.0, 45.0):  # up, up, then a reversal through the play
        loop.run(1.5, lambda t: (Mode.ANGLE, math.radians(target_deg), False))
        assert math.degrees(world.truth().free_tip_angle) == pytest.approx(target_deg, abs=2.0)
        loop.run(2.5, lambda t: (Mode.ANGLE, math.radians(target_deg), False))
        # and it stays there: the creep was cancelled, not waited out
        assert math.degrees(world.truth().free_tip_angle) == pytest.approx(target_deg, abs=2.0)


def plant(phi, phi0=0.8, k=0.3):
    """Force (N) of an analytic spring contact: k N/rad beyond phi0."""
    return max(0.0, k * (phi - phi0))


def test_force_pid_converges_on_an_analytic_plant_with_lag():
    c = ForceController(ForceGains(), (0.0, 2.5))
    c.reset(0.7)
    phi_tip = 0.7
    dt = 0.002
    target = 20 * GF
    for _ in range(int(4.0 / dt)):
        f = plant(phi_tip)
        cmd = c.step(target, f, f > 0.5 * GF, dt)
        phi_tip += (cmd - phi_tip) * dt / 0.12  # first-order lag of the tip
    assert plant(phi_tip) == pytest.approx(target, abs=0.3 * GF)


def test_force_pid_anti_windup_takes_back_rejected_increments():
    c = ForceController(ForceGains(), (0.0, 2.5))
    c.reset(1.0)
    c.seeking = False
    for _ in range(500):
        c.step(20 * GF, 0.0, True, 0.002)
        c.reject_last()  # the envelope let nothing through
    assert c.base == pytest.approx(1.0)
    c.back_calculate(0.9)
    assert c.base == pytest.approx(0.9)


def test_compensator_moves_the_free_tip_with_the_tissue(free_bench):
    cfg, bc = free_bench
    model = CatheterModel(bc)

    class Pred:
        def predict(self, t):
            return 0.002 * math.sin(2 * math.pi * 0.37 * t)

    # no PID-only reference measurement and no ramp: the feed-forward itself from the start
    comp = MotionCompensator(Compensation(reference_s=0.0, ramp_s=0.0, repetitive_harmonics=0), model,
                             model.response, contact_direction=-math.pi / 2)
    est = TissueEstimate(0.0, 0.0, 0.0, 0.37, 0.0, 0.002, 0.37, 1.0)
    base = math.radians(55)
    offs = [comp.feedforward(est, t, base, Pred()) for t in np.linspace(0, 2.7, 200)]
    # the wall normal is -y: tissue moving toward the catheter (+s) needs less bending
    t_peak_ahead = 0.25 / 0.37 - comp.last_delay  # the feed-forward peaks τ_d before the tissue
    i = int(np.argmin(offs))
    assert np.linspace(0, 2.7, 200)[i] == pytest.approx(t_peak_ahead, abs=0.1)
    # amplitude: the free tip moves ~±2 mm along y
    y = [model.normal_position(base + o, -math.pi / 2) - model.normal_position(base, -math.pi / 2) for o in offs]
    assert max(y) - min(y) > 3e-3


def test_delay_model_from_frequency_response_rows():
    dm = DelayModel.from_rows([{"freq_hz": 0.1, "delay_s": 0.6}, {"freq_hz": 0.5, "delay_s": 0.4}])
    assert dm.delay(0.3) == pytest.approx(0.5)
    assert dm.delay(2.0) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="increasing"):
        DelayModel((0.5, 0.1), (0.1, 0.2))
