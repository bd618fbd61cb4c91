"""Zaber stage drivers (binary and ASCII) against the protocol emulators over real ptys."""
from __future__ import annotations

import dataclasses
import math
import time

import pytest

from sim.emulators.pty_port import SerialEmulator
from sim.emulators.stage import X_SERIES_STAGE, StageModel, StageSpec
from sim.emulators.zaber_ascii import ZaberAsciiDevice
from sim.emulators.zaber_binary import ZaberBinaryDevice
from slave.devices import Actuator, DeviceError
from slave.drivers.stage import StageConfig
from slave.drivers.zaber_ascii import ZaberAsciiStage
from slave.drivers.zaber_binary import ZaberBinaryStage

BINARY_SPEC = StageSpec()  # T-LSR-like: 0.496 µm microsteps
ASCII_SPEC = X_SERIES_STAGE
PROTOCOLS = {
    "binary": (ZaberBinaryDevice, ZaberBinaryStage, BINARY_SPEC, 9600, 25.0),
    "ascii": (ZaberAsciiDevice, ZaberAsciiStage, ASCII_SPEC, 115200, 50.0),
}


class Bench:
    def __init__(self, protocol: str, tmp_path, spec_overrides: dict | None = None, homed: bool = True, **config):
        device_cls, self.driver_cls, default_spec, baud, command_hz = PROTOCOLS[protocol]
        self.spec = StageSpec(**{**default_spec.__dict__, **(spec_overrides or {})})
        extra = {} if homed or protocol == "binary" else {"homed": False}  # T-Series has no such flag
        self.device = device_cls(StageModel(self.spec, time.monotonic()), **extra)
        self.emulator = SerialEmulator(self.device, baud=baud, link=tmp_path / "zaber0")
        settings = dict(port=str(tmp_path / "zaber0"), microstep_m=self.spec.microstep_m, baud=baud,
                        timeout=0.3, reconnect_interval=0.1, command_hz=command_hz)
        settings.update(config)
        self.config = StageConfig(**settings)
        self.driver = None

    def connect(self):
        self.driver = self.driver_cls(self.config)
        return self.driver

    def close(self):
        if self.driver is not None:
            self.driver.close()
        self.emulator.close()


@pytest.fixture(params=sorted(PROTOCOLS))
def make_bench(request, tmp_path):
    benches = []

    def make(spec_overrides=None, homed=True, **config):
        bench = Bench(request.param, tmp_path, spec_overrides, homed, **config)
        benches.append(bench)
        return bench

    make.protocol = request.param
    yield make
    for bench in benches:
        bench.close()


def wait_for(predicate, timeout=3.0, interval=0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return False


def settled(driver, position, tol):
    try:
        state = driver.read()
    except DeviceError:
        return False
    return abs(state.position - position) <= tol and not state.moving


def test_reads_position_in_metres_from_microsteps(make_bench):
    bench = make_bench({"start_position": 10_000})
    driver = bench.connect()
    assert isinstance(driver, Actuator)
    state = driver.read()
    assert state.position == pytest.approx(10_000 * bench.spec.microstep_m, abs=1e-12)
    assert not state.moving and state.fault is None


def test_command_moves_the_carriage_with_unit_conversion(make_bench):
    zero = PROTOCOLS[make_bench.protocol][2].max_position - 1000  # mounted reversed: handle 0 near the far end
    bench = make_bench({"start_position": zero})
    bench.config = dataclasses.replace(bench.config, zero_microsteps=zero, direction=-1)
    driver = bench.connect()
    driver.command(0.0042, 0.01)
    expected_steps = zero - round(0.0042 / bench.spec.microstep_m)
    assert wait_for(lambda: round(bench.device.stage.position) == expected_steps and not bench.device.stage.busy)
    assert bench.device.stage.speed == pytest.approx(0.01 / bench.spec.microstep_m, rel=0.01)
    assert wait_for(lambda: settled(driver, 0.0042, bench.spec.microstep_m))


def test_streamed_commands_become_rate_limited_wire_traffic(make_bench):
    bench = make_bench()
    driver = bench.connect()
    start, calls, t0 = time.monotonic(), 0, time.monotonic()
    while time.monotonic() - t0 < 0.6:  # a 500 Hz loop streaming a 10 mm/s ramp
        driver.command(min(0.004, 0.01 * (time.monotonic() - t0)), 0.015)
        calls += 1
        time.sleep(0.002)
    elapsed = time.monotonic() - start
    assert calls > 150
    assert driver.moves_sent <= bench.config.command_hz * elapsed + 2
    assert driver.moves_sent >= 5
    assert wait_for(lambda: settled(driver, 0.004, 2 * bench.spec.microstep_m))


def test_commands_are_clamped_to_the_configured_envelope(make_bench):
    bench = make_bench(handle_max=0.006, max_speed=0.02)
    driver = bench.connect()
    driver.command(0.5, 10.0)
    assert wait_for(lambda: settled(driver, 0.006, bench.spec.microstep_m))
    assert bench.device.stage.position * bench.spec.microstep_m == pytest.approx(0.006, abs=bench.spec.microstep_m)
    assert bench.device.stage.speed <= 0.02 / bench.spec.microstep_m * 1.01
    with pytest.raises(ValueError, match="finite"):
        driver.command(math.nan, 0.01)


def test_rejected_command_is_a_clear_device_error(make_bench):
    # the stage is shorter (10 mm) than the envelope the driver was configured for (21 mm)
    bench = make_bench({"max_position": round(0.010 / PROTOCOLS["binary"][2].microstep_m)})
    if isinstance(bench.device, ZaberAsciiDevice):
        bench.close()
        bench = make_bench({"max_position": round(0.010 / ASCII_SPEC.microstep_m)})
    driver = bench.connect()
    driver.command(0.015, 0.01)
    errors = []

    def rejected():
        try:
            driver.read()
        except DeviceError as exc:
            errors.append(str(exc))
            return True
        return False

    assert wait_for(rejected)
    assert any(word in errors[0] for word in ("absolute position invalid", "BADDATA")), errors[0]


def test_silent_device_times_out_then_recovers(make_bench):
    bench = make_bench()
    driver = bench.connect()
    driver.read()
    bench.emulator.mute()
    assert wait_for(lambda: not _ok(driver), timeout=2.0)
    with pytest.raises(DeviceError, match="reply"):
        for _ in range(50):
            driver.read()
            time.sleep(0.02)
    bench.emulator.mute(False)
    assert wait_for(lambda: _ok(driver), timeout=2.0)


def test_unplugged_port_reconnects(make_bench):
    bench = make_bench()
    driver = bench.connect()
    driver.command(0.002, 0.01)
    assert wait_for(lambda: settled(driver, 0.002, 2 * bench.spec.microstep_m))
    bench.emulator.replug(down_s=0.4)
    assert wait_for(lambda: _ok(driver), timeout=3.0)
    assert driver.reconnects == 1
    assert driver.read().position == pytest.approx(0.002, abs=2 * bench.spec.microstep_m)  # state survived
    driver.command(0.003, 0.01)
    assert wait_for(lambda: settled(driver, 0.003, 2 * bench.spec.microstep_m))


def test_unplug_is_reported_while_down(make_bench):
    bench = make_bench()
    driver = bench.connect()
    bench.emulator.replug(down_s=0.0)  # plugged straight back in: the old fd is dead all the same
    seen = []

    def failed():
        try:
            driver.read()
        except DeviceError as exc:
            seen.append(str(exc))
            return True
        return False

    assert wait_for(failed, timeout=2.0), "a dead port must be reported"
    assert wait_for(lambda: _ok(driver), timeout=3.0)


def test_stop_halts_a_move(make_bench):
    bench = make_bench()
    driver = bench.connect()
    driver.command(0.02, 0.005)
    assert wait_for(lambda: bench.device.stage.position * bench.spec.microstep_m > 0.001)
    driver.stop()
    assert wait_for(lambda: not bench.device.stage.busy)
    assert bench.device.stage.position * bench.spec.microstep_m < 0.01


def test_home_run_clears_the_missing_reference(make_bench):
    bench = make_bench({"start_position": 3_000}, homed=False)
    driver = bench.connect()
    if isinstance(bench.device, ZaberAsciiDevice):
        assert driver.read().fault.startswith("WR")  # the device says it has no reference yet
    driver.home()
    assert wait_for(lambda: settled(driver, 0.0, 0.5 * bench.spec.microstep_m))
    assert bench.device.stage.position == 0 and bench.device.stage.homed
    assert wait_for(lambda: driver.read().fault is None)


def test_missing_port_fails_fast(tmp_path):
    config = StageConfig(port=str(tmp_path / "nothing-here"), microstep_m=1e-6, timeout=0.1)
    for driver_cls in (ZaberBinaryStage, ZaberAsciiStage):
        with pytest.raises(DeviceError, match="could not connect"):
            driver_cls(config, connect_timeout=0.3)


def test_config_from_dict_names_unknown_keys():
    with pytest.raises(ValueError, match="bogus"):
        StageConfig.from_dict({"port": "/dev/null", "microstep_m": 1e-6, "bogus": 1})
    with pytest.raises(ValueError, match="microstep_m"):
        StageConfig(port="/dev/null", microstep_m=-1.0)
    cfg = StageConfig(port="/dev/null", microstep_m=0.5e-6, zero_microsteps=1000, direction=-1)
    assert cfg.to_handle(cfg.to_microsteps(0.0123)) == pytest.approx(0.0123, abs=0.5e-6)


def _ok(driver) -> bool:
    try:
        driver.read()
        return True
    except DeviceError:
        return False
