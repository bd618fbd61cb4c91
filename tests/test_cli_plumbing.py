"""The shared command-line plumbing: one-line errors, exit status 2, no tracebacks."""
import subprocess
import sys

import pytest

from shared.cli import run_cli


def test_unknown_command_exits_2_with_one_line(capsys):
    rc = run_cli("prog", "d", {}, ["nonsense"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "invalid choice" in err


@pytest.mark.parametrize("prog", ["catheter-sim", "catheter-slave", "catheter-master", "catheter-router"])
def test_entry_points_reject_bad_input_without_traceback(prog):
    mod = {"catheter-sim": "sim.cli", "catheter-slave": "slave.cli", "catheter-master": "master.cli",
           "catheter-router": "router.cli"}[prog]
    out = subprocess.run([sys.executable, "-m", mod, "--no-such-flag"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("latency", ["-0.01", "nan", "0.25"])
def test_a_camera_latency_out_of_range_is_refused_before_any_device_opens(latency, tmp_path):
    # the stage port does not exist: a check made after opening it would name the stage instead
    out = subprocess.run([sys.executable, "-m", "slave.cli", "run", "--zaber-ascii", str(tmp_path / "no-such-pty"),
                          "--camera", "http://127.0.0.1:9/stream.mjpg", "--mm-per-px", "0.2", "--base-px", "1", "1",
                          "--camera-latency-s", latency, "--duration", "1"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "--camera-latency-s" in out.stderr, out.stderr
