"""Every fault path of the slave core, driven deliberately, and the handle envelope under any input."""
import math

import numpy as np
import pytest

from shared.contract.targets import CommandKind, Mode
from shared.units import GF, MM
from slave.config import SlaveConfig, with_overrides
from slave.core import SlaveCore
from slave import safety
from test_slave_fakes import Bench


def enabled_bench(**cfg) -> Bench:
    config = with_overrides(SlaveConfig(), cfg) if cfg else SlaveConfig()
    b = Bench(lambda a, t, s: SlaveCore(a, t, force_sensor=s, calibration=None, config=config))
    b.command(CommandKind.ENABLE)
    b.run(0.2, (Mode.HANDLE, 10 * MM))
    return b


def faults(b):
    return [e for e in b.core.drain_events() if e.kind == "fault"]


def test_watchdog_holds_when_the_master_goes_silent_and_reset_recovers():
    b = enabled_bench()
    b.run(0.1, (Mode.HANDLE, 14 * MM))  # moving up
    b.core.drain_events()
    st = b.run(0.09)  # silent < 100 ms: still following
    assert "watchdog" not in st.faults
    st = b.run(0.05)
    assert "watchdog" in st.faults and st.mode == "hold"
    held = b.actuator.position
    st = b.run(0.5)
    assert b.actuator.position == pytest.approx(held, abs=0.2 * MM)  # stopped, did not go on to 14 mm
    st = b.run(0.2, (Mode.HANDLE, 14 * MM))  # targets while faulted are not acted upon
    assert b.actuator.position == pytest.approx(held, abs=0.2 * MM)
    ev = faults(b)
    assert len(ev) == 1 and "no valid target" in ev[0].reason
    b.command(CommandKind.RESET)
    st = b.run(0.5, (Mode.HANDLE, 14 * MM))
    assert st.faults == () and st.handle == pytest.approx(14 * MM, abs=1e-6)


def test_master_lost_is_a_latched_safe_hold():
    b = enabled_bench()
    b.core.master_lost(b.t)
    here = b.actuator.position
    st = b.run(0.3, (Mode.HANDLE, 18 * MM))
    assert "master_lost" in st.faults and b.actuator.position == pytest.approx(here, abs=0.1 * MM)
    assert any("liveliness" in e.reason for e in faults(b))
    b.command(CommandKind.RESET)
    st = b.run(0.6, (Mode.HANDLE, 18 * MM))
    assert st.faults == () and st.handle == pytest.approx(18 * MM, abs=1e-6)


def test_camera_error_and_camera_stale_hold():
    b = enabled_bench()
    b.tracker.fail = True
    st = b.run(0.1, (Mode.HANDLE, 16 * MM))
    assert "camera" in st.faults and "unplugged" in st.fault_reasons["camera"]
    b.command(CommandKind.RESET)  # cause still there -> kept
    st = b.step((Mode.HANDLE, 16 * MM))
    assert "camera" in st.faults
    b.tracker.fail = False
    b.step((Mode.HANDLE, 16 * MM))
    b.command(CommandKind.RESET)
    st = b.run(0.1, (Mode.HANDLE, 16 * MM))
    assert st.faults == ()
    b.run(0.5, (Mode.HANDLE, 10 * MM))
    b.tracker.frozen = True  # frames stop arriving while the handle is on its way to 21 mm
    st = b.run(0.2, (Mode.HANDLE, 21 * MM))
    assert "camera" not in st.faults
    st = b.run(0.1, (Mode.HANDLE, 21 * MM))
    assert "camera" in st.faults and "stale" in st.fault_reasons["camera"]
    held = b.actuator.position
    st = b.run(0.5, (Mode.HANDLE, 21 * MM))
    assert b.actuator.position == pytest.approx(held, abs=0.1 * MM)
    assert b.actuator.position < 10 * MM + 20 * MM * 0.3 + 0.1 * MM  # stopped at the fault


def test_hard_force_limit_relaxes_and_latches_until_the_force_is_gone():
    b = enabled_bench()
    b.run(0.5, (Mode.HANDLE, 15 * MM))
    b.sensor.force = 65 * GF
    st = b.step((Mode.HANDLE, 15 * MM))
    assert "hard_force" in st.faults and not st.enabled
    st = b.run(1.0, (Mode.HANDLE, 15 * MM))
    assert b.actuator.position == pytest.approx(0.0, abs=1e-6)  # relaxed the tip
    b.command(CommandKind.RESET)  # still over the limit
    st = b.step()
    assert "hard_force" in st.faults
    b.sensor.force = 0.0
    b.step()
    b.command(CommandKind.RESET)
    st = b.step()
    assert st.faults == ()
    assert not st.enabled  # re-enable is the operator's decision
    b.command(CommandKind.ENABLE)
    st = b.run(0.5, (Mode.HANDLE, 5 * MM))
    assert st.enabled and st.handle == pytest.approx(5 * MM, abs=1e-6)


def test_soft_force_limit_backs_off_even_in_handle_mode():
    b = enabled_bench()
    b.run(0.5, (Mode.HANDLE, 15 * MM))
    b.sensor.force = 50 * GF  # 10 gf over the soft limit, below the hard one
    st = b.run(0.5, (Mode.HANDLE, 15 * MM))
    assert st.faults == ()
    assert b.actuator.position < 15 * MM - 0.5 * MM
    b.sensor.force = 20 * GF
    st = b.run(1.0, (Mode.HANDLE, 15 * MM))
    assert st.handle == pytest.approx(15 * MM, abs=1e-6)


@pytest.mark.parametrize("hold", ["watchdog", "hold mode"])
def test_a_hold_stays_where_the_soft_force_limit_pulled_it(hold):
    """A held handle on beating tissue: the limit backs it off during a beat's peak, and the
    hold does not push it back into the tissue once the force dips below the limit again."""
    b = enabled_bench()
    b.run(0.5, (Mode.HANDLE, 15 * MM))
    if hold == "watchdog":
        st = b.run(0.3)                              # the master goes silent: a latched safe hold
        assert "watchdog" in st.faults
        target = None
    else:
        target = (Mode.HOLD, 0.0)
        st = b.run(0.1, target)
        assert st.mode == "hold" and st.faults == ()
    held = b.actuator.position
    for _ in range(3):                               # three beats: 50 gf peaks, 25 gf troughs
        b.sensor.force = 50 * GF
        b.run(0.3, target)
        b.sensor.force = 25 * GF
        b.run(0.5, target)
    backed = b.actuator.position
    assert backed < held - 1.0 * MM                  # each peak pulled it back ...
    b.run(1.0, target)
    assert b.actuator.position == pytest.approx(backed, abs=1e-6)   # ... and the hold kept it there


def test_actuator_error_stops_and_latches():
    b = enabled_bench()
    b.actuator.fail_read = True
    st = b.step((Mode.HANDLE, 15 * MM))
    assert "actuator" in st.faults and st.handle is None
    assert b.actuator.stops >= 1
    b.actuator.fail_read = False
    st = b.run(0.2, (Mode.HANDLE, 15 * MM))
    assert "actuator" in st.faults  # latched until reset
    b.command(CommandKind.RESET)
    st = b.run(0.4, (Mode.HANDLE, 15 * MM))
    assert st.faults == () and st.handle == pytest.approx(15 * MM, abs=1e-6)


def test_force_sensor_error_and_estop():
    b = enabled_bench()
    b.sensor.fail = True
    st = b.step((Mode.HANDLE, 12 * MM))
    assert "force_sensor" in st.faults
    b.sensor.fail = False
    b.step()
    b.command(CommandKind.RESET)
    b.command(CommandKind.ENABLE)
    st = b.run(0.1, (Mode.HANDLE, 12 * MM))
    assert st.faults == ()
    b.command(CommandKind.ESTOP)
    st = b.step((Mode.HANDLE, 20 * MM))
    assert "estop" in st.faults and not st.enabled and b.actuator.stops >= 1
    b.command(CommandKind.ENABLE)  # refused while latched
    assert any(e.kind == "rejected" and "enable refused" in e.reason for e in b.core.drain_events())


def test_no_input_moves_the_handle_outside_its_limits():
    rng = np.random.default_rng(7)
    b = enabled_bench()
    lim = b.core.config.limits
    garbage = [math.nan, math.inf, -math.inf, -1.0, 1.0, 1e300, -1e-3, 0.03]
    prev = None
    for i in range(3000):
        r = rng.random()
        if r < 0.45:
            value = float(rng.uniform(-0.01, 0.03))
        elif r < 0.6:
            value = garbage[rng.integers(len(garbage))]
        else:
            value = float(rng.choice([0.0, lim.handle_max]))
        mode = [Mode.HANDLE, Mode.HOLD, Mode.FORCE][rng.integers(3)] if rng.random() < 0.1 else Mode.HANDLE
        if rng.random() < 0.02:
            b.sensor.force = float(rng.uniform(0, 80 * GF))
        if rng.random() < 0.01:
            b.command(CommandKind.RESET)
            b.command(CommandKind.ENABLE)
        st = b.step((mode, value) if rng.random() < 0.97 else None)
        assert lim.handle_min <= st.handle_setpoint <= lim.handle_max
        assert lim.handle_min - 1e-12 <= b.actuator.position <= lim.handle_max + 1e-12
        if prev is not None:
            assert abs(st.handle_setpoint - prev) <= lim.speed_max * b.dt + 1e-12
        prev = st.handle_setpoint
    for pos, speed in b.actuator.commands:
        assert lim.handle_min <= pos <= lim.handle_max and 0 < speed <= lim.speed_max


def test_check_target_and_limit_handle_units():
    lim = SlaveConfig().limits
    from shared.contract.targets import ServoTarget
    assert safety.check_target(ServoTarget(Mode.FORCE, 20 * GF, False, 1, 0.0), lim) is None
    assert "force" in safety.check_target(ServoTarget(Mode.FORCE, 45 * GF, False, 1, 0.0), lim)
    assert "angle" in safety.check_target(ServoTarget(Mode.ANGLE, 3.0, False, 1, 0.0), lim)
    assert safety.check_target(ServoTarget(Mode.HOLD, math.nan, False, 1, 0.0), lim) is None
    cmd = safety.limit_handle(0.05, 0.010, 0.002, lim)
    assert cmd.position == pytest.approx(0.010 + 0.02 * 0.002)
    cmd = safety.limit_handle(math.nan, 0.010, 0.002, lim)
    assert cmd.position == pytest.approx(0.010)
