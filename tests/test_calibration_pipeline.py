"""The shipped path end to end: a calibration session recorded on the simulated bench through
its sensors, fitted by ``catheter-slave calibrate`` (its main function), and the closed-loop
scenarios run on the written file, on walls the calibration never pressed on; the reference is
the simulator's true contact force."""
from __future__ import annotations

import functools

import pytest

from shared.calibration import load_calibration
from sim.scenarios import run_scenario
from sim.scenarios.calibration import recorded_session
from sim.scenarios.setup import default_bench
from sim.scenarios.walls import BENCH_WALLS, CALIBRATION_WALLS, HELD_OUT_WALLS, SCENARIO_WALLS, Wall, overlapping
from slave.cli import main as slave_main


@pytest.fixture(scope="module")
def cal_file(tmp_path_factory):
    session = recorded_session(default_bench(), verbose=False)         # recorded (or cached) on the bench
    out = tmp_path_factory.mktemp("cal") / "cal.json"
    assert slave_main(["calibrate", str(session), "-o", str(out), "--no-progress"]) == 0
    return out


def test_scenario_walls_are_not_calibration_walls():
    assert not overlapping(CALIBRATION_WALLS, HELD_OUT_WALLS + tuple(SCENARIO_WALLS.values())
                           + tuple(BENCH_WALLS.values()))
    assert len(HELD_OUT_WALLS) == 3 and len({(w.y_mm, w.tilt_deg) for w in HELD_OUT_WALLS}) == 3


def test_the_file_is_complete(cal_file):
    cal = load_calibration(cal_file)
    assert not cal.missing and cal.delay.freqs_hz[-1] >= 1.0 and cal.prb.rest is not None


@pytest.mark.parametrize("wall", HELD_OUT_WALLS, ids=lambda w: f"y{w.y_mm:g}-tilt{w.tilt_deg:g}")
def test_static_wall_estimated_feedback_on_held_out_walls(cal_file, wall: Wall):
    for setpoint in (8.0, 15.0, 25.0):
        out = run_scenario("static-wall", [f"setpoint_gf={setpoint}", "feedback=estimated", f"wall_y_mm={wall.y_mm}",
                                           f"tissue.tilt_deg={wall.tilt_deg}"], calibration=str(cal_file))
        assert not out["faults"]
        assert out["steady_state_error_gf"] <= 1.5, (setpoint, out)     # against the true force


def test_moving_wall_on_the_file(cal_file):
    out = run_scenario("moving-wall", ["feedback=estimated", "tissue.amplitude_mm=5", "tissue.freq_hz=0.37",
                                       "duration_s=20", "eval_s=12"],
                       calibration=str(cal_file))
    assert not out["faults"]
    assert out["fti_ratio"] >= 2.0 and out["in_band_frac"] >= 0.9


def test_cache_lives_per_user_and_is_keyed_on_the_code(tmp_path, monkeypatch):
    import sim.scenarios.calibration as C
    monkeypatch.delenv(C.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert C.cache_dir() == tmp_path / "xdg" / "catheter-teleop" and C.cache_dir().is_dir()
    monkeypatch.setenv(C.CACHE_ENV, str(tmp_path / "explicit"))
    assert C.cache_dir() == tmp_path / "explicit"
    # an edited fitter (any byte of its source) changes the key of every fit
    src = tmp_path / "src"
    (src / "slave").mkdir(parents=True)
    (src / "slave" / "calibrate.py").write_text("x = 1\n")
    monkeypatch.setattr(C, "_ROOT", src)
    before = C.source_hash(C.FITTER_SOURCES)
    (src / "slave" / "calibrate.py").write_text("x = 2\n")
    assert C.source_hash(C.FITTER_SOURCES) != before


def test_a_fit_whose_code_changed_on_disk_while_it_ran_is_not_cached(tmp_path, monkeypatch):
    import slave.calibrate
    import sim.scenarios.calibration as C
    src = tmp_path / "src"
    (src / "slave").mkdir(parents=True)
    fitter = src / "slave" / "calibrate.py"
    fitter.write_text("x = 1\n")
    monkeypatch.setattr(C, "_ROOT", src)
    monkeypatch.setattr(C, "_loaded_fitter_hash", functools.cache(C._loaded_fitter_hash.__wrapped__))
    monkeypatch.setenv(C.CACHE_ENV, str(tmp_path / "cache"))
    session = tmp_path / "session.json"
    session.write_text("{}")

    def fit_while_edited(path, progress=None):
        fitter.write_text("x = 2\n")                          # someone saves the fitter mid-fit
        return "the fit of the old code", None

    monkeypatch.setattr(slave.calibrate, "calibrate_session", fit_while_edited)
    assert C.fitted_calibration(session, verbose=False) == "the fit of the old code"
    assert not (tmp_path / "cache" / "calibrations").exists()


def test_cli_flags_on_bad_input_exit_2(tmp_path):
    import subprocess
    import sys
    bad = tmp_path / "cal.json"
    bad.write_text('{"version": 1}')
    for argv in (["scenario", "static-wall", "--calibration", str(bad), "--json"],
                 ["scenario", "static-wall", "--calibration", str(tmp_path / "missing.json")],
                 ["calibration-session", "record", str(tmp_path / "s"), "--seed", "x"]):
        proc = subprocess.run([sys.executable, "-m", "sim.cli", *argv], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1


def test_cache_keeps_only_the_recent_sessions(tmp_path):
    import os

    import sim.scenarios.calibration as C
    for i in range(5):
        d = tmp_path / f"s{i}"
        d.mkdir()
        os.utime(d, (1000 + i, 1000 + i))
    (tmp_path / ".s9.tmp").mkdir()                         # another process still recording
    C._prune(tmp_path, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".s9.tmp", "s2", "s3", "s4"]
