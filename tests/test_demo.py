"""``catheter-sim demo``: the main job, end to end (slave process + master process over Zenoh),
shortened; the slave runs on the bench's calibration file (a session recorded on it and fitted,
cached per bench configuration and code)."""
import json
import subprocess
import sys

from master.session_log import read_session, session_summary
from master.report import sequence_check
from sim.commands.demo import METRIC_KEYS


def test_demo_runs_the_session_writes_log_and_report_and_prints_metrics(tmp_path):
    log = tmp_path / "demo.mcap"
    out = subprocess.run([sys.executable, "-m", "sim.cli", "demo", "--duration", "12",
                          "--log", str(log), "--json"], capture_output=True, text=True, timeout=400, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(METRIC_KEYS) <= set(result)
    # the scripted session did its job on the simulated bench: contact held within the clinical
    # band most of the time, never near the hard limit, no fault, nothing rejected
    assert result["max_force_gf"] is not None and 10.0 < result["max_force_gf"] < 60.0
    assert result["in_band_frac"] > 0.5
    assert result["fti_gfs"] > 0 and result["fti_fixed_handle_gfs"] > 0
    # force control on the beating tissue gives more FTI than the handle held where the tip
    # touches (even with the shortened timeline, whose baseline has little time to relax)
    assert result["fti_ratio"] > 1.2
    assert 13.0 < result["fixed_handle_mm"] < 18.0
    # the sensorless estimate against the bench sensor at the camera frame's time
    assert result["force_est_rmse_gf"] is not None and result["force_est_rmse_gf"] < 6.0
    assert result["faults"] == []
    assert result["freq_est_hz"] is None or abs(result["freq_est_hz"] - 1.2) < 0.2  # the default 1.2 Hz heart
    # per-step windows: the uncompensated and compensated holds, and the fixed handle
    for label in ("contact", "compensation", "fixed"):
        w = result["windows"][label]
        assert {"rms_error_gf", "mean_force_gf", "max_force_gf", "in_band_frac"} <= set(w), label
        assert w["max_force_gf"] <= result["max_force_gf"] + 1e-9
    assert abs(result["windows"]["compensation"]["mean_force_gf"] - 20.0) < 6.0
    # the log holds every channel with its schema and no measured message the master did not log
    summary = session_summary(log)
    topics = set(summary["channels"])
    assert {f"catheter/cath0/{c}" for c in ("master/servo", "master/command", "slave/measured", "slave/feedback",
                                            "slave/event", "slave/shape")} <= topics
    msgs = read_session(log)
    assert sequence_check(msgs["master/servo"])["missing"] == 0
    assert sequence_check(msgs["slave/measured"])["missing"] == result["measured_gaps"]
    assert len(msgs["slave/measured"]) >= result["measured_received"]  # the log closes a little later
    report = tmp_path / "demo_report"
    for name in ("force.png", "ripple.png", "fti.png", "tip_angle.png", "handle.png", "frequency.png", "summary.json"):
        assert (report / name).stat().st_size > 1000, name
    rep = json.loads((report / "summary.json").read_text())
    assert rep["metrics"]["fti_gfs"] == result["fti_gfs"]
    # the report command gives the same summary from the log alone
    again = subprocess.run([sys.executable, "-m", "master.cli", "report", str(log), "--out", str(tmp_path / "r2"),
                            "--json"], capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and json.loads(again.stdout)["metrics"] == rep["metrics"]
