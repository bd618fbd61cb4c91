"""Emulated stage kinematics against the analytic trapezoidal profile (simulated time)."""
from __future__ import annotations

import numpy as np
import pytest

from sim.emulators.stage import Motion, StageModel, StageSpec


def test_trapezoidal_move_matches_analytic_profile():
    stage = StageModel(StageSpec(max_position=100_000), now=0.0)
    v, a, d = 10_000.0, 100_000.0, 20_000.0
    stage.set_speed(v)
    stage.set_accel(a)
    stage.move_absolute(d, now=0.0)
    t_total = d / v + v / a  # accelerate, cruise, decelerate: 2.1 s
    positions, t_prev, x_prev, v_peak = [], 0.0, 0.0, 0.0
    for t in np.arange(0.01, t_total - 0.02, 0.01):
        stage.update(t)
        v_peak = max(v_peak, (stage.position - x_prev) / (t - t_prev))
        t_prev, x_prev = t, stage.position
        positions.append(stage.position)
    assert stage.busy
    assert v_peak <= v * 1.001
    # mid-cruise position: x(t) = v t - v²/(2a)
    stage_at = StageModel(StageSpec(max_position=100_000), now=0.0)
    stage_at.set_speed(v)
    stage_at.set_accel(a)
    stage_at.move_absolute(d, now=0.0)
    stage_at.update(1.0)
    assert stage_at.position == pytest.approx(v * 1.0 - v * v / (2 * a), abs=20)
    stage.update(t_total + 0.02)
    assert not stage.busy and stage.position == d
    assert np.all(np.diff(positions) >= 0)


def test_velocity_mode_stops_at_travel_end_and_flags_it():
    stage = StageModel(StageSpec(max_position=10_000, start_position=9_000), now=0.0)
    stage.move_velocity(5_000.0, now=0.0)
    stage.update(1.0)
    assert stage.position == 10_000 and stage.motion is Motion.IDLE
    assert stage.take_limit_event() and not stage.take_limit_event()


def test_home_and_stop():
    stage = StageModel(StageSpec(start_position=5_000), now=0.0)
    stage.home(now=0.0)
    stage.update(2.0)
    assert stage.position == 0 and stage.homed and not stage.busy
    stage.move_absolute(40_000, now=2.0)
    stage.update(2.5)
    x_stop_cmd = stage.position
    stage.stop(now=2.5)
    stage.update(3.5)
    v0 = stage.speed  # cruising when stopped: braking distance v²/(2a)
    assert stage.position == pytest.approx(x_stop_cmd + v0 * v0 / (2 * stage.accel), rel=0.02)
    assert not stage.busy


@pytest.mark.parametrize("bad", [-1.0, 10**9, float("nan")])
def test_out_of_range_targets_are_refused(bad):
    stage = StageModel(StageSpec(), now=0.0)
    with pytest.raises(ValueError, match="target"):
        stage.move_absolute(bad, now=0.0)
