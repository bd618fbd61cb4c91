"""The slave process on its real drivers against the emulated bench in another process (Zaber
ASCII over a pty, Net F/T over UDP, the camera as an MJPEG stream): the hardware demo end to
end, and the loss of each device puts the slave in safe hold within its limits, with recovery
on reset once the device is back."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from argparse import Namespace

import pytest

from _teleop import free_port, master, stream, wait_for
from sim.commands.demo import HARDWARE_LIMITS, STAGE_TIMEOUT_S, hardware_slave_command, start_bench, stop_process
from sim.commands.demo import METRIC_KEYS
from sim.tissue import RespirationHeartbeat


def _refusals(log) -> list[str]:
    """The slave's fault and rejection events in a demo's log (what a failed check reports)."""
    from shared.mcaplog import iter_log
    out = []
    for channel, _, payload in iter_log(log):
        if channel.endswith("slave/event"):
            ev = json.loads(payload)
            if ev.get("kind") in ("fault", "rejected"):
                out.append(f"{ev['kind']} at {ev.get('slave_time', 0.0):.3f} s: {ev.get('reason')}")
    return out


MARGIN_S = 0.35
"""Detection slack on top of a limit: the loop's and the devices' scheduling on a shared machine."""


def test_hardware_demo_completes_with_the_in_process_metrics_keys(tmp_path):
    log = tmp_path / "hw.mcap"
    # the demo's full 30 s timeline: the heart-rate filter locks on the cardiac waveform with
    # respiration within it, not within a shortened one
    out = subprocess.run([sys.executable, "-m", "sim.cli", "demo", "--hardware",
                          "--tissue-freq-hz", "1.2", "--log", str(log), "--json"],
                         capture_output=True, text=True, timeout=400, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(METRIC_KEYS) <= set(result) and result["hardware"] is True
    assert result["faults"] == [] and result["rejected"] == 0, _refusals(log)
    # the estimate is the mean over the window's last quarter (under 2 s), in which the breath's
    # sinus arrhythmia holds the true rate anywhere within 1.2 Hz ± its depth: 3 % of such a rate
    rsa_hz = RespirationHeartbeat(heart_hz=1.2).to_spec()["rsa_depth_hz"]
    assert abs(result["freq_est_hz"] - 1.2) <= rsa_hz + 0.03 * (1.2 + rsa_hz)
    assert result["in_band_frac"] > 0.8 and 10.0 < result["max_force_gf"] < 45.0
    assert result["force_est_rmse_gf"] is not None and result["force_est_rmse_gf"] < 4.5
    assert result["fti_ratio"] > 1.5
    assert "measured_gaps" in result


def _fault_after(link, name: str, since: float) -> float | None:
    """Slave time (s) of the first fault event ``name`` after ``since``."""
    for ev in list(link.events):
        if ev.get("kind") == "fault" and ev.get("reason", "").startswith(name) and ev.get("slave_time", 0) >= since:
            return ev["slave_time"]
    return None


@pytest.mark.parametrize("device, off, on, fault, limit", [
    ("stage", "unplug stage", "plug stage", "actuator", STAGE_TIMEOUT_S),
    ("netft", "mute netft", "unmute netft", "force_sensor", HARDWARE_LIMITS["limits.force_sensor_timeout"]),
    ("camera", "stop camera", "start camera", "camera", HARDWARE_LIMITS["limits.camera_timeout"]),
])
def test_losing_a_device_holds_the_slave_and_reset_recovers_once_it_is_back(tmp_path, device, off, on, fault, limit):
    args = Namespace(tissue_freq_hz=1.0, tissue_amplitude_mm=2.0, tissue_resp_mm=0.0, seed=0)
    bench, endpoints = start_bench(args, tmp_path, control=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    slave = subprocess.Popen(hardware_slave_command(endpoints, endpoint, "none", 90.0), stdout=subprocess.PIPE,
                             text=True)
    session = None
    try:
        assert json.loads(slave.stdout.readline())["ready"]
        session, link = master(endpoint)
        link.send_command("enable")
        stream(link, 1.0, "handle", 0.008)                  # knob to 8 mm: in free space
        assert link.latest["measured"]["faults"] == []

        bench.stdin.write(off + "\n")
        bench.stdin.flush()
        t_off = json.loads(bench.stdout.readline())["t"]     # the bench's clock: the machine's monotonic clock
        stream(link, limit + MARGIN_S + 0.3, "handle", 0.012)
        t_fault = _fault_after(link, fault, t_off)
        assert t_fault is not None, f"no {fault} fault: {list(link.events)[-5:]}"
        print(f"{device}: safe hold {t_fault - t_off:.3f} s after the loss (limit {limit} s)")
        assert t_fault - t_off <= limit + MARGIN_S
        m = link.latest["measured"]
        assert fault in m["faults"] and m["mode"] == "hold"
        held = m["handle_setpoint"]
        stream(link, 0.5, "handle", 0.006)                   # a new request while the fault is latched
        m = link.latest["measured"]
        assert m["mode"] == "hold" and m["handle_setpoint"] == pytest.approx(held, abs=20e-6)   # safe hold

        link.send_command("reset")                           # the device is still gone: the fault persists
        stream(link, 0.3, "hold")
        assert fault in link.latest["measured"]["faults"]

        bench.stdin.write(on + "\n")
        bench.stdin.flush()
        assert json.loads(bench.stdout.readline())["ok"]
        time.sleep(1.5)                                      # the driver reconnects / restarts the stream

        def recovered():
            link.send_command("reset")
            stream(link, 0.2, "hold")
            return link.latest["measured"]["faults"] == []
        assert wait_for(recovered, 5.0, step=0.0)
        link.send_command("enable")
        stream(link, 1.0, "handle", 0.010)
        m = link.latest["measured"]
        assert m["faults"] == [] and m["handle"] == pytest.approx(0.010, abs=0.5e-3)
    finally:
        if session is not None:
            session.close()
        for proc in (slave, bench):
            stop_process(proc)
