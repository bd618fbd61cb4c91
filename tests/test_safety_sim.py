"""Faults driven on the simulated bench's device twins (World.fail) and the hard force limit
against the true force: the slave's response checked on the ground truth."""
import math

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


def loop_on(bench, **kw):
    cfg, bc = bench
    world = World(cfg, seed=5, handle0=0.014)
    world.force_sensor.bias()
    core = build_slave(world, cfg, calibration=bc, **kw)
    loop = ClosedLoop(world, core)
    loop.command(CommandKind.ENABLE)
    loop.run(0.5, lambda t: (Mode.HANDLE, 0.015, False))
    return world, core, loop


def test_camera_lost_holds_the_handle(bench):
    world, core, loop = loop_on(bench)
    world.tracker.fail("USB camera unplugged")
    loop.run(0.3, lambda t: (Mode.HANDLE, 0.020, False))
    assert "camera" in core.faults
    here = world.truth().handle
    loop.run(1.0, lambda t: (Mode.HANDLE, 0.020, False))
    assert world.truth().handle == pytest.approx(here, abs=2e-4)
    assert any("unplugged" in e.reason for e in loop.events)


def test_actuator_driver_error_latches(bench):
    world, core, loop = loop_on(bench)
    world.actuator.fail("serial timeout")
    loop.run(0.1, lambda t: (Mode.HANDLE, 0.020, False))
    assert "actuator" in core.faults and core.state.handle is None


def test_hard_force_limit_relaxes_the_tip_on_the_true_force(bench):
    # a force target is capped by validation, so drive the knob straight into the wall
    world, core, loop = loop_on(bench, overrides={"limits.soft_force": 25 * GF, "limits.hard_force": 27 * GF})
    peak = 0.0
    for _ in range(80):
        loop.run(0.05, lambda t: (Mode.HANDLE, 0.021, False))
        peak = max(peak, world.truth().force_magnitude)
        if "hard_force" in core.faults:
            break
    assert "hard_force" in core.faults
    loop.run(1.5, None)
    assert world.truth().handle < 0.005           # relaxed toward 0
    assert world.truth().force_magnitude < 1 * GF  # off the tissue
    assert peak < 40 * GF                          # tripped promptly
