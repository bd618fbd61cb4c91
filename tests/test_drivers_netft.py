"""Net F/T driver against the RDT emulator over real UDP sockets on loopback."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from sim.emulators.force_source import ConstantWrench
from sim.emulators.netft import NetFTConfig as EmulatorConfig
from sim.emulators.netft import NetFTEmulator
from slave.devices import DeviceError, ForceSensor
from slave.drivers.netft import NetFTConfig, NetFTSensor


def wait_for(predicate, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def fresh(sensor, after):
    try:
        w = sensor.read()
    except DeviceError:
        return False
    return w is not None and w.stamp > after


@pytest.fixture
def source():
    return ConstantWrench((0.12, -0.34, 0.05, 0.0, 0.0, 0.002))


def test_reads_si_from_counts_with_configured_calibration(source):
    # the box reports 500 000 counts/N and 2e6 counts/N·m; the driver must be told the same
    emu_cfg = EmulatorConfig(counts_per_force=5e5, counts_per_torque=2e6, rate_hz=500)
    with NetFTEmulator(source, config=emu_cfg) as emu, \
            NetFTSensor(NetFTConfig(host="127.0.0.1", port=emu.address[1], counts_per_force=5e5,
                                    counts_per_torque=2e6)) as sensor:
        assert isinstance(sensor, ForceSensor)
        w = sensor.read()
        assert (w.fx, w.fy, w.fz, w.tz) == pytest.approx((0.12, -0.34, 0.05, 0.002), abs=2e-6)
        assert w.planar_magnitude == pytest.approx(math.hypot(0.12, 0.34), abs=1e-5)
        t0 = w.stamp
        assert wait_for(lambda: fresh(sensor, t0))
        assert sensor.lost == 0


def test_rotation_maps_sensor_axes_to_the_planar_frame(source):
    # sensor mounted with its z axis along the catheter's -y, x along x
    rotation = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))
    with NetFTEmulator(source, config=EmulatorConfig(rate_hz=500)) as emu, \
            NetFTSensor(NetFTConfig(host="127.0.0.1", port=emu.address[1], rotation=rotation)) as sensor:
        w = sensor.read()
        expected = np.asarray(rotation) @ np.array([0.12, -0.34, 0.05])
        assert (w.fx, w.fy, w.fz) == pytest.approx(tuple(expected), abs=2e-6)


def test_bias_zeroes_the_present_load(source):
    with NetFTEmulator(source, config=EmulatorConfig(rate_hz=500)) as emu, \
            NetFTSensor(NetFTConfig(host="127.0.0.1", port=emu.address[1])) as sensor:
        sensor.bias()
        assert wait_for(lambda: abs(sensor.read().fy) < 1e-6)
        source.values = (0.12, -0.24, 0.05, 0.0, 0.0, 0.002)  # 0.1 N less pressing on y
        assert wait_for(lambda: sensor.read().fy == pytest.approx(0.1, abs=1e-6))


def test_stale_stream_is_an_error_and_recovers_by_itself(source):
    with NetFTEmulator(source, config=EmulatorConfig(rate_hz=500)) as emu, \
            NetFTSensor(NetFTConfig(host="127.0.0.1", port=emu.address[1], stale_after=0.05,
                                    restart_interval=0.1)) as sensor:
        sensor.read()
        emu.mute()  # the box loses power
        assert wait_for(lambda: not fresh(sensor, 0.0))
        with pytest.raises(DeviceError, match="no record"):
            sensor.read()
        emu.mute(False)  # back, but not streaming until asked again
        t_back = time.monotonic()
        assert wait_for(lambda: fresh(sensor, t_back))
        assert sensor.restarts >= 1


def test_sensor_error_status_is_a_device_error():
    bad = ConstantWrench((0.0,) * 6)
    with NetFTEmulator(bad, config=EmulatorConfig(rate_hz=500)) as emu, \
            NetFTSensor(NetFTConfig(host="127.0.0.1", port=emu.address[1])) as sensor:
        bad.values = (float("inf"), 0.0, 0.0, 0.0, 0.0, 0.0)
        with pytest.raises(DeviceError, match="status"):
            assert wait_for(lambda: sensor.read() is None, timeout=1.0)


def test_no_box_fails_at_connect():
    with NetFTEmulator(ConstantWrench(), config=EmulatorConfig(rate_hz=100)) as emu:
        port = emu.address[1]
    with pytest.raises(DeviceError, match="no RDT record"):
        NetFTSensor(NetFTConfig(host="127.0.0.1", port=port, connect_timeout=0.2))


def test_config_validation():
    with pytest.raises(ValueError, match="rotation"):
        NetFTConfig(host="127.0.0.1", rotation=((2.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0)))
    with pytest.raises(ValueError, match="counts_per_force"):
        NetFTConfig(host="127.0.0.1", counts_per_force=0.0)
    with pytest.raises(ValueError, match="bogus"):
        NetFTConfig.from_dict({"host": "127.0.0.1", "bogus": 1})


def test_records_waiting_in_the_socket_are_not_a_silent_box(source):
    """A receive thread that was not scheduled leaves records in the socket: read() takes them
    instead of calling the box silent; a box that really went silent still is."""
    with NetFTEmulator(source, config=EmulatorConfig(rate_hz=500)) as emu, \
            NetFTSensor(NetFTConfig(host="127.0.0.1", port=emu.address[1], stale_after=0.05)) as sensor:
        sensor._closed.set()                       # the receive thread stops taking records
        sensor._thread.join(timeout=1.0)
        time.sleep(0.12)                           # > stale_after: records pile up in the socket
        before = sensor.records
        w = sensor.read()
        assert w is not None and sensor.records > before and time.monotonic() - w.stamp < 0.05
        emu.mute()
        time.sleep(0.12)
        with pytest.raises(DeviceError, match="no record"):
            sensor.read()
        sensor._closed.clear()                     # let close() send the stop request
