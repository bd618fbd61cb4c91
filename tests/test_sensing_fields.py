"""The force estimate's uncertainty, validity reason, range and range posteriors on
``slave/measured``, and the loop statistics key."""
from __future__ import annotations

import math

import jsonschema
import pytest

from shared.bands import band_posteriors
from shared.contract.messages import SCHEMAS, encode
from shared.units import GF
from sim.scenarios.runner import ClosedLoop
from sim.scenarios.setup import build_slave
from sim.scenarios.setup import bench_with_wall, default_bench
from sim.world import World
from shared.contract.targets import CommandKind, Mode, ServoTarget
from slave.loop import RateLoop


def test_band_posteriors_are_the_gaussian_mass_per_band():
    p = band_posteriors(25 * GF, 1 * GF)
    assert p["safe"] == pytest.approx(1.0, abs=1e-6) and sum(p.values()) == pytest.approx(1.0)
    p = band_posteriors(15 * GF, 2 * GF)                   # on the boundary: half and half
    assert p["insufficient"] == pytest.approx(0.5) and p["safe"] == pytest.approx(0.5, abs=1e-6)
    p = band_posteriors(36 * GF, 1 * GF)                   # 1 σ above the upper bound: Φ(1)
    assert p["excessive"] == pytest.approx(0.5 * (1 + math.erf(1 / math.sqrt(2))), abs=1e-9)
    assert band_posteriors(40 * GF, 0.0) == {"insufficient": 0.0, "safe": 0.0, "excessive": 1.0}
    with pytest.raises(ValueError):
        band_posteriors(math.nan, 1.0)


def test_measured_carries_sigma_range_and_posteriors_in_contact():
    cfg = bench_with_wall(default_bench(), 0.026)   # the scenarios' bench: its calibration is cached
    world = World(cfg, seed=2, handle0=0.014)
    core = build_slave(world, cfg, feedback="estimated", verbose=False)
    loop = ClosedLoop(world, core)
    loop.command(CommandKind.ENABLE)
    loop.run(0.3, lambda t: (Mode.HOLD, 0.0, False))
    first = core.state.measured()
    assert first["force_estimate_reason"] is None or isinstance(first["force_estimate_reason"], str)
    loop.run(5.0, lambda t: (Mode.FORCE, 20 * GF, False))
    m = core.state.measured()
    assert world.truth().in_contact and m["contact"]
    assert m["force_estimate"] is not None and m["force_estimate_reason"] is None
    assert 0 < m["force_estimate_sigma"] < 5 * GF
    assert m["force_range"] == "safe"
    post = m["force_range_posteriors"]
    assert set(post) == {"insufficient", "safe", "excessive"} and sum(post.values()) == pytest.approx(1.0)
    assert post["safe"] == max(post.values())
    body = {"v": 1, "seq": 1, "stamp": 1.0, **m}
    jsonschema.validate(body, SCHEMAS["measured"])
    encode("measured", body, validate=True)                # the compiled check agrees
    bad = {**body, "force_range_posteriors": {"safe": 2.0}}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, SCHEMAS["measured"])
    with pytest.raises(ValueError):
        encode("measured", bad, validate=True)


def test_recent_loop_stats_from_another_thread():
    ticks = []
    clock = {"t": 0.0}

    def fake_clock():
        return clock["t"]

    def fake_sleep(dt):
        clock["t"] += dt

    def tick(now):
        ticks.append(now)
        clock["t"] += 0.0003 if len(ticks) % 10 else 0.0025   # every tenth tick overruns a 2 ms period
    loop = RateLoop(500.0, tick, clock=fake_clock, sleep=fake_sleep, spin=0.0)
    loop.run(max_ticks=200)
    st = loop.recent_stats()
    assert st["ticks"] == 200 and st["overruns"] == 20 and st["skipped"] >= 0
    assert st["work_p50_us"] == pytest.approx(300.0, rel=1e-6) and st["work_max_us"] == pytest.approx(2500.0, rel=1e-6)
    assert st["jitter_p99_us"] > 100.0


def test_frame_worker_core_estimates_off_the_loop_thread_and_faults_on_estimator_errors():
    import threading
    import time

    from shared.contract.targets import Command
    from sim.scenarios.setup import moving_wall_bench
    from slave import safety
    from slave.core import SlaveCore

    world, cfg = moving_wall_bench(freq_hz=0.5, amplitude=0.002, wall_y=0.026)
    base = build_slave(world, cfg, feedback="estimated", verbose=False)
    core = SlaveCore(base.actuator, base.tracker, force_sensor=base.force_sensor, calibration=base.calibration,
                     config=base.config, frame_worker=True)
    seen_threads = set()
    update = core.force_estimator.update

    def spy(*a, **k):
        seen_threads.add(threading.current_thread().name)
        return update(*a, **k)
    core.force_estimator.update = spy
    try:
        assert [t.name for t in core.helper_threads] == ["force-estimator"]
        core.submit_command(Command(CommandKind.ENABLE, 1, 0.0), 0.0)
        t = 0.0
        for k in range(2500):                       # 5 s of bench time, the worker keeping up
            t += 0.002
            world.advance(t)
            core.submit_target(ServoTarget(Mode.FORCE, 15 * GF, False, k + 1, t), t)
            core.tick(t)
            time.sleep(0.0002)
        st = core.state
        assert seen_threads == {"force-estimator"}
        assert st.contact and st.force_estimate is not None and st.tissue is not None
        assert abs(st.force_estimate - world.truth().force_magnitude) < 3 * GF

        def broken(*a, **k):
            raise RuntimeError("solver blew up")
        core.force_estimator.update = broken
        for k in range(200):
            t += 0.002
            world.advance(t)
            core.tick(t)
            time.sleep(0.0002)
        assert safety.ESTIMATOR in core.faults
    finally:
        core.close()
