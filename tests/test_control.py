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

    class Pred:  # a tissue filter's prediction of a 2 mm sinusoid at 0.37 Hz
        def predict_periodic(self, t, advance, gain=None, min_gain=0.2, harmonics=None):
            g = max(gain(0.37), min_gain) if gain is not None else 1.0
            return 0.002 * math.sin(2 * math.pi * 0.37 * (t + advance(0.37))) / g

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


class SinePred:
    """A tissue filter's prediction of a sinusoid of ``amp`` (m) at ``freq`` (Hz)."""

    def __init__(self, amp: float, freq: float) -> None:
        self.amp, self.freq = amp, freq

    def predict_periodic(self, t, advance, gain=None, min_gain=0.2, harmonics=None):
        g = max(gain(self.freq), min_gain) if gain is not None else 1.0
        return self.amp * math.sin(2 * math.pi * self.freq * (t + advance(self.freq))) / g

    def periodic_rate(self, gain=None, min_gain=0.2, harmonics=None):
        g = max(gain(self.freq), min_gain) if gain is not None else 1.0
        return 2 * math.pi * self.freq * self.amp / g


@pytest.mark.parametrize("amp_mm, freq, capped", [(3.0, 1.2, True), (1.0, 0.3, False), (5.0, 1.5, None)])
def test_compensator_keeps_the_knob_within_its_share_of_the_speed_limit(free_bench, amp_mm, freq, capped):
    """Capped (True), free (False), or off (None: less than min_speed_cap of the motion fits)."""
    cfg, bc = free_bench
    model = CatheterModel(bc)
    speed_max, share, fast_gain = 0.020, 0.45, 1.0 / (1.0 - model.response.creep_frac)
    comp = MotionCompensator(Compensation(reference_s=0.0, ramp_s=0.0, repetitive_harmonics=0, speed_share=share),
                             model, model.response, contact_direction=-math.pi / 2, speed_max=speed_max,
                             handle_gain=fast_gain)
    est = TissueEstimate(0.0, 0.0, 0.0, freq, 0.0, amp_mm * 1e-3, freq, 1.0)
    base = math.radians(55)
    ts = np.arange(0.0, 3.0 / freq, 0.002)
    offs = np.array([comp.feedforward(est, t, base, SinePred(amp_mm * 1e-3, freq)) for t in ts])
    # the knob's own trajectory through the map, amplified by the creep cancellation as the
    # actuation inverse does it: its speed, by finite differences, after the first check
    knob = np.array([model.handle_for_angle(base + o) for o in offs]) * fast_gain
    speed = np.abs(np.diff(knob)) / np.diff(ts)
    peak = float(np.max(speed[ts[1:] > 0.1]))
    if capped is None:
        assert comp.too_fast and np.all(offs == 0.0)
        assert comp.reason.startswith("compensation off: the tissue moves faster than the handle follows")
    elif capped:
        assert comp.speed_cap < 0.95
        assert peak == pytest.approx(share * speed_max, rel=0.2)
        assert "scaled to 45% of the handle's 20 mm/s" in comp.reason
    else:
        assert comp.speed_cap == 1.0
        assert peak < share * speed_max
        assert "handle's" not in comp.reason


def test_delay_model_from_frequency_response_rows():
    dm = DelayModel.from_rows([{"freq_hz": 0.1, "delay_s": 0.6}, {"freq_hz": 0.5, "delay_s": 0.4}])
    assert dm.delay(0.3) == pytest.approx(0.5)
    assert dm.delay(2.0) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="increasing"):
        DelayModel((0.5, 0.1), (0.1, 0.2))


def test_compensator_ramps_its_offset_out_when_the_lock_is_lost_instead_of_dropping_it(free_bench):
    """A confidence dip below ``min_confidence`` cuts the feed-forward over ``ramp_s``, on the
    last motion model: no tick-to-tick step beyond the motion's own plus the ramp's (dropping
    it at once would step by the whole offset)."""
    cfg, bc = free_bench
    model = CatheterModel(bc)
    ramp = 0.5
    comp = MotionCompensator(Compensation(reference_s=0.0, ramp_s=ramp, repetitive_harmonics=0), model,
                             model.response, contact_direction=-math.pi / 2)
    pred = SinePred(3e-3, 0.3)
    base, dt = math.radians(55), 0.002
    locked = TissueEstimate(0.0, 0.0, 0.0, 0.3, 0.0, 3e-3, 0.3, 1.0)
    doubted = TissueEstimate(0.0, 0.0, 0.0, 0.3, 0.0, 3e-3, 0.3, 0.2)
    ts = np.arange(0.0, 4.0, dt)
    lost_at = 2.5
    offs = np.array([comp.feedforward(locked if t < lost_at else doubted, t, base, pred) for t in ts])
    assert comp.scale == 0.0 and offs[-1] == 0.0
    assert comp.reason == "no lock on the tissue motion"
    steps = np.abs(np.diff(offs))
    motion_step = float(np.max(steps[(ts[1:] > 1.5) & (ts[1:] < lost_at)]))  # the locked feed-forward's own
    ramp_step = float(np.max(np.abs(offs))) * dt / ramp
    assert float(np.max(steps[ts[1:] >= lost_at])) <= motion_step + 1.1 * ramp_step
    assert 1.1 * ramp_step + motion_step < 0.05 * float(np.max(np.abs(offs)))
    # it is gone within the ramp, not held on
    assert np.all(offs[ts >= lost_at + ramp + 2 * dt] == 0.0)
