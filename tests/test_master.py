"""Master side without a slave: operator state, input devices (keys, TOML script, serial knob
on a real pty), force-feedback rendering, console screen, CLI errors."""
import math
import os
import subprocess
import sys
import time
import tty

import pytest

from master.console import gauge, render_screen
from master.feedback import Cue, FeedbackRenderer, band_of
from master.inputs import KeyboardInput, ScriptedSession, SerialKnob, load_script, parse_keys
from master.operator import STEP, Action, OperatorState, apply
from shared.units import GF

MM = 1e-3
DEMO = os.path.join(os.path.dirname(__file__), "..", "master", "sessions", "demo.toml")


def test_operator_modes_nudges_limits_clutch_and_commands():
    s = OperatorState()
    s, _ = apply(s, Action("mode", "handle"))
    for _ in range(100):
        s, _ = apply(s, Action("nudge", 1))
    assert s.handle == pytest.approx(21.0 * MM)  # clamped to the knob's travel
    s, _ = apply(s, Action("clutch"))
    s2, _ = apply(s, Action("nudge", -1))
    assert s2.handle == s.handle  # the clutch decouples the input
    s, _ = apply(s, Action("clutch"))
    s, _ = apply(s, Action("nudge", -1))
    assert s.handle == pytest.approx(21.0 * MM - STEP["handle"])
    s, _ = apply(s, Action("set", 30.0 * GF, mode="force"))
    assert s.force == pytest.approx(30.0 * GF) and s.mode == "handle"
    s, _ = apply(s, Action("mode", "force"))
    assert s.value == pytest.approx(30.0 * GF)
    s, cmd = apply(s, Action("command", "estop"))
    assert cmd == "estop"
    s, _ = apply(s, Action("compensation"))
    assert s.motion_compensation
    with pytest.raises(ValueError, match="mode"):
        apply(s, Action("mode", "warp"))
    with pytest.raises(ValueError, match="value"):
        apply(s, Action("set", math.nan, mode="angle"))


def test_keys_map_to_actions_and_keyboard_reads_a_pipe():
    acts = parse_keys("3+\x1b[A\x1b[Bme rq?")
    assert [a.kind for a in acts] == ["mode", "nudge", "nudge", "nudge", "compensation", "command", "command", "command", "quit"]
    assert [a.value for a in acts if a.kind == "command"] == ["enable", "estop", "reset"]
    r, w = os.pipe()
    kb = KeyboardInput(r)
    assert kb.poll(0.0) == []
    os.write(w, b"2+")
    assert [a.kind for a in kb.poll(0.1)] == ["mode", "nudge"]
    os.close(w)
    kb.poll(0.2)
    assert kb.finished
    os.close(r)


def test_demo_script_loads_with_phases_and_ramps():
    steps, end, meta = load_script(DEMO)
    assert end == 30.0 and meta["setpoint_gf"] == 20.0
    sess = ScriptedSession(DEMO, time_scale=0.5)
    labels = [p["label"] for p in sess.phases()]
    assert labels[:3] == ["enable", "approach", "contact"] and "compensation" in labels and "fixed" in labels
    assert sess.end == 15.0
    first = sess.poll(0.0)
    assert Action("command", "enable") in first
    # the approach ramps the handle target from 0 to 14 mm over 2 s (1 s at time scale 0.5)
    sess.poll(0.15)
    mid = [a for a in sess.poll(0.65) if a.kind == "set"]
    assert mid[-1].mode == "handle" and mid[-1].value == pytest.approx(7.0 * MM, rel=1e-6)
    late = [a for a in sess.poll(1.2) if a.kind == "set"]
    assert late[-1].value == pytest.approx(14.0 * MM)
    sess.poll(15.0)
    assert sess.finished


@pytest.mark.parametrize("text, match", [
    ('[[step]]\nat = -1\n', "'at'"),
    ('[[step]]\nat = 1\n[[step]]\nat = 0.5\n', "time order"),
    ('[[step]]\nat = 0\nmode = "fly"\n', "mode"),
    ('[[step]]\nat = 0\nvalue = 5\n', "needs a mode"),
    ('[[step]]\nat = 0\nspeed = 5\n', "unknown key"),
    ('end = 3\n', "no \\[\\[step\\]\\]"),
    ('[[step]\n', "script"),
])
def test_bad_scripts_are_refused_naming_the_step(tmp_path, text, match):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_script(p)


def test_feedback_scaling_saturation_bands_and_staleness():
    r = FeedbackRenderer(gain=2.0, limit=0.5, stale_after=0.2)
    c = r.render(20.0 * GF, 0.01)
    assert c.command == pytest.approx(2.0 * 20.0 * GF) and c.band == "safe" and not c.saturated and not c.pulse
    c = r.render(50.0 * GF, 0.01)
    assert c.command == 0.5 and c.saturated and c.band == "excessive" and c.pulse
    c = r.render(50.0 * GF, 0.5)
    assert c.stale and c.command == 0.0 and c.band is None
    assert band_of(14.9 * GF) == "insufficient" and band_of(15.0 * GF) == "safe"
    assert band_of(35.0 * GF) == "safe" and band_of(35.1 * GF) == "excessive"
    with pytest.raises(ValueError, match="limit"):
        FeedbackRenderer(limit=0.0)


def test_console_screen_shows_gauge_bands_and_state():
    assert gauge(30.0, width=60).count("#") == 29  # 30 of 60 gf: half the cells, less the 15 gf edge mark
    assert gauge(None).count("#") == 0
    snap = {"measured": {"mode": "force", "enabled": True, "handle": 0.0123, "handle_setpoint": 0.0124,
                         "tip": [0.07, 0.02, math.radians(40.0)], "force_estimate": 0.2, "force_measured": None,
                         "contact": True, "faults": ["watchdog"], "rejected": 3, "tissue_frequency": 1.02},
            "feedback": {"force": 40.0 * GF, "band": "excessive"}}
    lines = render_screen(OperatorState(mode="force", motion_compensation=True), snap, 0.00042, True,
                          [{"kind": "fault", "reason": "watchdog: no target"}])
    text = "\n".join(lines)
    for s in ("40.0 gf", "EXCESSIVE", "40.0 deg", "12.30 mm", "force", "ON", "1.02 Hz", "watchdog", "0.42 ms",
              "SPACE e-stop"):
        assert s in text, s


def test_serial_knob_over_a_pty_sets_targets_and_receives_force_feedback():
    master_fd, slave_fd = os.openpty()
    tty.setraw(master_fd)
    state = {"mode": "handle", "handle": 5.0 * MM}
    knob = SerialKnob(os.ttyname(slave_fd), mode_of=lambda: state["mode"], value_of=lambda m: state[m])
    try:
        def device(text):
            os.write(master_fd, text.encode())
            time.sleep(0.05)
            return knob.poll(0.0)
        assert device("POS 10.0\n") == []  # first position: the reference
        acts = device("POS 12.5\n")
        assert acts == [Action("set", pytest.approx(5.0 * MM + 2.5 * MM), mode="handle")]
        assert device("BTN clutch\n") == [Action("clutch", True)]
        assert device("POS 20.0\n") == []  # clutched: the knob moves freely
        assert device("BTN clutch\nPOS 20.0\n") == [Action("clutch", False)]  # re-referenced on release
        assert device("POS 21.0\n") == [Action("set", pytest.approx(5.0 * MM + 1.0 * MM), mode="handle")]
        assert device("BTN estop\nPOS nan\ngarbage\n") == [Action("command", "estop")]
        knob.feedback(Cue(command=0.25, force=0.3, band="excessive", saturated=False, pulse=True, stale=False))
        time.sleep(0.05)
        assert os.read(master_fd, 1024) == b"FF 0.25000 excessive 1\n"
        assert knob.sent == 1
    finally:
        knob.close()
        os.close(master_fd)
        os.close(slave_fd)


def test_console_cli_rejects_bad_input_with_one_line(tmp_path):
    bad = tmp_path / "s.toml"
    bad.write_text("[[step]]\nat = -3\n")
    out = subprocess.run([sys.executable, "-m", "master.cli", "console", "--script", str(bad), "--no-console",
                          "--connect", "tcp/127.0.0.1:9"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = subprocess.run([sys.executable, "-m", "master.cli", "report", str(tmp_path / "none.mcap")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "no such file" in out.stderr


def test_session_metrics_compare_the_estimate_at_its_frame_time_and_scale_the_baseline():
    """Report metrics from measured columns against analytic values: a sinusoidal contact
    force held around 20 gf, an estimate that is the true force of a frame 50 ms old (tip_age),
    and a fixed-handle phase half as long with a known force-time integral."""
    import numpy as np
    from master.report import SETTLE_S, session_metrics
    t = np.arange(0.0, 30.0, 0.002)
    phases = {"contact": 3.0, "compensation": 9.0, "fixed": 19.0, "release": 24.0}
    truth = lambda tt: np.where(tt < 19.0, (20.0 + 4.0 * np.sin(2 * np.pi * tt)) * GF,  # noqa: E731
                                np.where(tt < 24.0, 5.0 * GF, 0.0))
    age = np.full_like(t, 0.05)
    s = {"t": t, "force_measured": truth(t), "force_estimate": truth(t - age), "tip_age": age,
         "tissue_frequency": np.full_like(t, 1.02)}
    m = session_metrics(s, phases, 20.0)
    win = (t >= 9.0 + SETTLE_S) & (t < 19.0)
    assert m["in_band_frac"] == 1.0 and m["contact_loss_frac"] == 0.0
    assert m["fti_gfs"] == pytest.approx(20.0 * (t[win][-1] - t[win][0]), rel=2e-3)
    assert m["rms_error_gf"] == pytest.approx(4.0 / math.sqrt(2), rel=1e-2)
    assert m["steady_state_error_gf"] < 0.05
    # compared at the frame time the estimate is exact (at the publishing time it would be ~0.9 gf off)
    assert m["force_est_rmse_gf"] < 0.02
    # the fixed phase (5 gf for 5 s less the settling) scaled to the compensation window's length
    fixed = (t >= 19.0 + SETTLE_S) & (t < 24.0)
    dur_c, dur_f = t[win][-1] - t[win][0], t[fixed][-1] - t[fixed][0]
    assert m["fti_fixed_handle_gfs"] == pytest.approx(5.0 * dur_c, rel=2e-3)
    assert m["fti_ratio"] == pytest.approx(4.0, rel=3e-3) and dur_f < dur_c
    assert m["freq_est_hz"] == pytest.approx(1.02) and m["max_force_gf"] == pytest.approx(24.0, abs=0.01)
