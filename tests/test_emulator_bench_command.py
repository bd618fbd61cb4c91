"""``catheter-sim bench --json``: a separate process serving the three devices, reached
through zaber-motion and the slave's own drivers, stopped by SIGTERM."""
from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time

import pytest

from sim.emulators.stage import T_SERIES_STAGE
from slave.drivers.analog import SerialAdc, SerialAdcConfig
from slave.drivers.netft import NetFTConfig, NetFTSensor
from slave.drivers.stage import StageConfig
from slave.drivers.zaber_ascii import ZaberAsciiStage
from slave.drivers.zaber_binary import ZaberBinaryStage

za = pytest.importorskip("zaber_motion.ascii")


@pytest.fixture
def bench_process():
    # tissue lowered so that the tip touches it near full knob travel
    proc = subprocess.Popen([sys.executable, "-m", "sim.cli", "bench", "--json", "--set", "tissue.point=[0.04,0.028]"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    yield proc
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=5)


def test_bench_serves_all_devices_and_stops_cleanly_on_sigterm(bench_process):
    line = bench_process.stdout.readline()
    endpoints = json.loads(line)
    assert list(endpoints)[:4] == ["zaber_binary", "zaber_ascii", "netft", "strain_adc"]
    assert re.fullmatch(r"/dev/pts/\d+", endpoints["strain_adc"])
    assert endpoints["camera"].startswith("http://127.0.0.1:")
    assert re.fullmatch(r"/dev/pts/\d+", endpoints["zaber_binary"])
    assert re.fullmatch(r"/dev/pts/\d+", endpoints["zaber_ascii"])
    host, port = endpoints["netft"].rsplit(":", 1)
    assert host == "127.0.0.1" and 0 < int(port) < 65536

    # Zaber's own library on the ASCII port
    connection = za.Connection.open_serial_port(endpoints["zaber_ascii"])
    try:
        assert connection.generic_command("get pos", 1, 1).data == "0"
    finally:
        connection.close()

    stage = ZaberBinaryStage(StageConfig(port=endpoints["zaber_binary"], microstep_m=T_SERIES_STAGE.microstep_m))
    ascii_stage = ZaberAsciiStage(StageConfig(port=endpoints["zaber_ascii"], microstep_m=T_SERIES_STAGE.microstep_m))
    sensor = NetFTSensor(NetFTConfig(host=host, port=int(port), stale_after=0.2))
    adc = SerialAdc(SerialAdcConfig(port=endpoints["strain_adc"], channels=("top", "bottom")))
    try:
        v_relaxed = adc.read() or _first_sample(adc)
        sensor.bias()
        time.sleep(0.1)
        assert sensor.read().planar_magnitude < 0.01  # biased: only noise left (N)
        ascii_stage.command(0.003, 0.01)
        stage.command(0.021, 0.02)  # full knob travel: the tip presses on the tissue
        deadline, force = time.monotonic() + 6.0, 0.0
        while time.monotonic() < deadline and force < 0.03:
            force = sensor.read().planar_magnitude
            time.sleep(0.05)
        assert force >= 0.03, f"no contact force seen through RDT ({force} N)"
        assert stage.read().position == pytest.approx(0.021, abs=2e-4)
        # the tip bent: both fibres' voltages fell (eq 4.1: angle up, voltage down)
        v_bent = adc.read()
        assert v_bent.volts[0] < v_relaxed.volts[0] - 0.5 and v_bent.volts[1] < v_relaxed.volts[1] - 0.2
        assert ascii_stage.read().position == pytest.approx(0.003, abs=T_SERIES_STAGE.microstep_m)
    finally:
        adc.close()
        sensor.close()
        stage.close()
        ascii_stage.close()

    bench_process.send_signal(signal.SIGTERM)
    assert bench_process.wait(timeout=5) == 0
    assert "stopped" in bench_process.stderr.read()


def _first_sample(adc, timeout=1.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = adc.read()
        if s is not None:
            return s
        time.sleep(0.01)
    raise AssertionError("no strain ADC sample")


def test_bench_bad_arguments_exit_2_with_one_line():
    proc = subprocess.run([sys.executable, "-m", "sim.cli", "bench", "--netft-port", "70000"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "--netft-port" in proc.stderr
    assert "Traceback" not in proc.stderr
