"""``slave.drivers.analog``: the serial ADC driver against the emulator on a pty, and the
NI-DAQmx backend (skipped without NI's driver)."""
from __future__ import annotations

import time

import pytest

from sim.emulators.pty_port import SerialEmulator
from sim.emulators.strain_adc import StrainAdcDevice
from slave.devices import AnalogSource, DeviceError
from slave.drivers.analog import NidaqConfig, NidaqSource, SerialAdc, SerialAdcConfig, nidaqmx_available, split_line


def _wait_sample(src, pred, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = src.read()
        if s is not None and pred(s):
            return s
        time.sleep(0.005)
    raise AssertionError("no matching sample")


def test_serial_adc_reads_the_emulated_voltages_and_notices_loss():
    volts = {"v": (2.5, 3.25)}
    emu = SerialEmulator(StrainAdcDevice(lambda t: volts["v"], rate_hz=100))
    adc = SerialAdc(SerialAdcConfig(port=emu.path, rate_hz=500, channels=("top", "bottom")))
    try:
        assert isinstance(adc, AnalogSource)
        assert adc.channels == ("top", "bottom")
        s = _wait_sample(adc, lambda s: True)
        assert s.volts == pytest.approx((2.5, 3.25), abs=1e-6)
        volts["v"] = (-1.0, 0.000123)
        s = _wait_sample(adc, lambda s: s.volts[0] < 0)
        assert s.volts == pytest.approx((-1.0, 0.000123), abs=1e-6)
        n0 = adc.samples
        time.sleep(0.2)
        assert 60 <= adc.samples - n0 <= 140  # the 500 Hz asked for, not the 100 Hz default
        assert adc.bad_lines == 0 and adc.lost == 0
        emu.mute()  # device stops answering: stale within stale_after
        time.sleep(0.25)
        with pytest.raises(DeviceError, match="no sample"):
            adc.read()
    finally:
        adc.close()
        emu.close()


def test_serial_adc_refuses_wrong_channels_and_bad_rate():
    emu = SerialEmulator(StrainAdcDevice(lambda t: (0.0, 0.0)))
    try:
        with pytest.raises(DeviceError, match="channels"):
            SerialAdc(SerialAdcConfig(port=emu.path, channels=("a", "b")))
        with pytest.raises(ValueError, match="rate_hz"):
            SerialAdc(SerialAdcConfig(port=emu.path, rate_hz=5000))
    finally:
        emu.close()
    with pytest.raises(DeviceError, match="cannot open"):
        SerialAdc(SerialAdcConfig(port="/dev/nonexistent-strain-adc"))


def test_split_line_checks_the_checksum():
    # "D,7,-5": D=0x44 ,=0x2C 7=0x37 ,=0x2C -=0x2D 5=0x35 → XOR 0x6B
    assert split_line(b"D,7,-5*6B\r\n") == ["D", "7", "-5"]
    assert split_line(b"D,7,-6*6B\r\n") is None
    assert split_line(b"D,7,-5*6b") == ["D", "7", "-5"]
    assert split_line(b"D,7,-5") is None and split_line(b"*\r\n") is None


def test_nidaq_backend():
    reason = nidaqmx_available()
    if reason is not None:
        pytest.skip(f"NI-DAQmx backend not testable here: {reason}")
    src = NidaqSource(NidaqConfig())
    try:
        assert src.read() is None or len(src.read().volts) == 2
    finally:
        src.close()
