"""SlaveCore through its public API with scripted devices: modes, limits, watchdog, events."""
import math

import pytest

from shared.contract.targets import CommandKind, Mode
from shared.units import GF, MM
from slave.config import SlaveConfig, with_overrides
from slave.core import SlaveCore
from test_slave_fakes import Bench


def make_bench(**cfg) -> Bench:
    config = with_overrides(SlaveConfig(), cfg) if cfg else SlaveConfig()
    return Bench(lambda a, t, s: SlaveCore(a, t, force_sensor=s, calibration=None, config=config))


def test_starts_disabled_and_does_not_move_on_targets():
    b = make_bench()
    start = b.actuator.position
    st = b.run(0.5, (Mode.HANDLE, 15 * MM))
    assert not st.enabled and st.mode == "hold"
    assert b.actuator.position == pytest.approx(start)
    assert st.faults == ()  # disabled: no watchdog


def test_handle_mode_reaches_target_at_speed_limit_and_reports_measured_fields():
    b = make_bench()
    b.command(CommandKind.ENABLE)
    start = b.actuator.position
    st = b.run(0.25, (Mode.HANDLE, 15 * MM))
    # 20 mm/s limit: after 0.25 s at most 5 mm travelled
    assert b.actuator.position - start <= 20 * MM * 0.25 + 1e-9
    assert b.actuator.position - start > 4 * MM
    st = b.run(0.5, (Mode.HANDLE, 15 * MM))
    assert st.handle == pytest.approx(15 * MM, abs=1e-6)
    assert st.mode == "handle"
    m = st.measured()
    for key in ("mode", "handle", "handle_setpoint", "tip", "force_estimate", "force_measured",
                "band", "contact", "faults", "rejected"):
        assert key in m
    assert m["handle_setpoint"] == pytest.approx(15 * MM)
    assert m["tip"] == [0.04, 0.02, 0.5]
    assert st.feedback() == {"force": 0.0, "band": "insufficient"}


def test_hold_mode_keeps_the_handle():
    b = make_bench()
    b.command(CommandKind.ENABLE)
    b.run(0.4, (Mode.HANDLE, 12 * MM))
    here = b.actuator.position
    st = b.run(0.5, (Mode.HOLD, 0.0))
    assert st.mode == "hold"
    assert b.actuator.position == pytest.approx(here, abs=1e-6)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, -1 * MM, 22 * MM, 1.0])
def test_bad_handle_values_are_rejected_and_never_acted_upon(value):
    b = make_bench()
    b.command(CommandKind.ENABLE)
    b.run(0.3, (Mode.HANDLE, 10 * MM))
    here = b.actuator.position
    st = b.run(0.2, (Mode.HANDLE, value))
    assert st.rejected == int(round(0.2 / b.dt))
    assert 0.0 <= b.actuator.position <= 21 * MM
    assert b.actuator.position == pytest.approx(here, abs=1e-6)
    events = b.core.drain_events()
    assert any(e.kind == "rejected" and "target.value" in e.reason for e in events)
    # bad targets do not feed the watchdog
    assert "watchdog" in st.faults


def test_out_of_order_target_is_rejected():
    b = make_bench()
    b.command(CommandKind.ENABLE)
    b.run(0.1, (Mode.HANDLE, 10 * MM))
    from shared.contract.targets import ServoTarget
    ok = b.core.submit_target(ServoTarget(Mode.HANDLE, 2 * MM, False, b.seq - 5, b.t), b.t)
    assert not ok
    assert any("seq" in e.reason for e in b.core.drain_events() if e.kind == "rejected")


def test_note_rejected_counts_and_reports():
    b = make_bench()
    b.core.note_rejected("stale stamp (0.9 s old)", 0.0)
    st = b.step()
    assert st.rejected == 1 and st.measured()["rejected"] == 1
    assert b.core.drain_events()[0].reason == "stale stamp (0.9 s old)"


def test_config_round_trip_and_bad_overrides():
    cfg = SlaveConfig()
    assert SlaveConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.rate_hz == 500 and cfg.limits.handle_max == pytest.approx(21 * MM)
    assert cfg.limits.speed_max == pytest.approx(20 * MM)
    assert cfg.limits.soft_force == pytest.approx(40 * GF) and cfg.limits.hard_force == pytest.approx(60 * GF)
    assert cfg.limits.watchdog_timeout == pytest.approx(0.1)
    with pytest.raises(ValueError, match="limits.nope"):
        with_overrides(cfg, {"limits.nope": 1})
    with pytest.raises(ValueError, match="rate_hz"):
        with_overrides(cfg, {"rate_hz": -5})
    with pytest.raises(ValueError, match="feedback"):
        with_overrides(cfg, {"feedback": "psychic"})
    for key, bad in (("estimation.tissue_relock_periods", 0),
                     ("estimation.tissue_relock_share", 0.0), ("estimation.tissue_relock_agree", math.nan),
                     ("estimation.tissue_harmonic_walk", -1e-4), ("estimation.friction_stick_range", math.inf),
                     ("compensation.speed_share", 1.5), ("compensation.ripple_signal", "vibes")):
        with pytest.raises(ValueError, match=key):
            with_overrides(cfg, {key: bad})


def test_modes_needing_a_calibration_are_refused_without_one():
    b = make_bench()
    b.command(CommandKind.ENABLE)
    assert not b.send(Mode.ANGLE, 0.6)
    assert any("calibration" in e.reason for e in b.core.drain_events())


class _PolledStage:
    """A stage read over a slow link: its position is sampled every ``period`` s and reported
    with the stamp of that sample until the next one (as a polled Zaber stage reports it)."""

    def __init__(self, inner, period: float) -> None:
        self.inner, self.period = inner, period
        self._state, self._next = None, -math.inf

    def read(self):
        st = self.inner.read()
        if st.stamp >= self._next:
            self._state, self._next = st, st.stamp + self.period
        return self._state

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_the_response_models_are_stepped_to_when_the_handle_was_measured_not_when_it_was_read():
    from sim.scenarios.setup import calibration_for, default_bench
    from slave.estimation.force import ForceEstimator
    cal = calibration_for(default_bench(), verbose=False)
    b = Bench(lambda a, t, s: SlaveCore(_PolledStage(a, 0.02), t, force_sensor=s, calibration=cal),
              actuator={"position": 10 * MM})
    reference = ForceEstimator(cal)  # fed the true handle on every tick
    b.command(CommandKind.ENABLE)
    worst = 0.0
    for k in range(int(0.8 / b.dt)):
        b.step((Mode.HANDLE, 20 * MM if k * b.dt < 0.4 else 10 * MM))  # strokes at the 20 mm/s limit
        reference.advance(b.t, b.actuator.position)
        t_frame = b.t - 0.06  # a camera frame's exposure, ~2 frames back
        if t_frame > 0.1:
            worst = max(worst, abs(b.core.force_estimator.effective_handle(t_frame) - reference.effective_handle(t_frame)))
    # samples 20 ms apart, stepped to their own stamps with the knob linear between them: well
    # under the ~0.1 mm that stamping each at the loop's read, or holding it over the step, costs
    assert worst < 0.03 * MM
