"""``catheter-slave calibrate`` on a session recorded on the simulated bench: the real path
(World -> rendered frames on disk -> vision -> fits -> calibration file -> loader), checked
against the simulator's ground truth."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from shared.calibration import Calibration, Geometry, PRBParams, from_json, load_calibration, to_json
from slave.calibrate import fit_handle_map, fit_prb, load_session, measure_session, online_rest, prb_pose_errors

pytest.importorskip("sim.world")
from sim.calibration_session import SessionPlan, generate_session  # noqa: E402
from sim.config import load_bench_config  # noqa: E402

from sim.scenarios.walls import CALIBRATION_WALLS  # noqa: E402

PLAN = SessionPlan(sweep_step_mm=3.0, settle_s=12.0, loaded_handles_mm=(12.0, 15.0, 18.0, 21.0), samples_per_handle=4,
                   sweep_freqs_hz=(0.4, 1.0, 2.0), sweep_cycles=3, press_walls=CALIBRATION_WALLS[:1], press_settle_s=2.0)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    return generate_session(tmp_path_factory.mktemp("session"), plan=PLAN, seed=3)


@pytest.fixture(scope="module")
def calibrated(session, tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "cal.json"
    proc = subprocess.run([sys.executable, "-m", "slave.cli", "calibrate", str(session), "-o", str(out), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out, json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def test_session_file_is_complete(session):
    data = json.loads(session.read_text())
    assert data["format"] == "catheter-calibration-session" and data["version"] == 2
    assert len(data["free_space"]) == 15 and len(data["loaded"]) == 16
    rec = data["response_record"]
    assert len(rec["t"]) == len(rec["handle"]) == len(rec["tip"]) > 100
    assert [s["freq_hz"] for s in rec["segments"]] == [0.4, 1.0, 2.0]
    (press,) = data["wall_presses"]
    assert press["normal"] == pytest.approx(list(CALIBRATION_WALLS[0].normal()))
    assert {r["direction"] for r in press["rows"]} == {"push", "pull"}
    assert all((session.parent / r["frame"]).is_file() for r in press["rows"])
    assert {r["direction"] for r in data["free_space"]} == {"push", "pull"}
    assert all((session.parent / r["frame"]).is_file() for r in data["free_space"] + data["loaded"])
    forces = np.array([np.hypot(*r["force"]) for r in data["loaded"]])
    truth = np.array([np.hypot(*t["force"]) for t in data["truth"]["loaded"]])
    np.testing.assert_allclose(forces, truth, rtol=0.06, atol=0.01)  # the biased force sensor reads the truth


def test_calibration_file_loads_and_matches_the_bench(calibrated, session):
    out, report, stderr = calibrated
    cal = load_calibration(out)
    bench = load_bench_config()
    assert cal.geometry.flex_length == pytest.approx(bench.catheter.flex_length)
    # the tip compliance's EI against the rod's; the curvature moment balance reads low
    assert cal.ei == pytest.approx(bench.catheter.ei, rel=0.1)      # measured: -5.5 % here (16 samples), +0.3 % on the default session
    assert report["ei"]["value_n_m2"] == pytest.approx(cal.ei) and report["ei"]["moment_balance"]["value_n_m2"] > 0
    tc = cal.tip_compliance
    assert tc is not None and 1.0 / tc.bending_per_nm2 == pytest.approx(cal.ei)
    assert 1.0 / tc.rotation_rad_per_nm == pytest.approx(bench.catheter.base_rot_stiffness, rel=0.1)
    assert report["tip_compliance"]["force_rmse_gf"] < 1.5
    data = json.loads(session.read_text())
    # handle map against the simulator's free-space angle on the push branch
    push = [(r["handle"], t["free_tip_angle"]) for r, t in zip(data["free_space"], data["truth"]["free_space"])
            if r["direction"] == "push"]
    h, phi = np.array(push).T
    assert np.max(np.abs(cal.free_angle(h, "push") - phi)) < math.radians(1.5)
    assert cal.free_curvature_ref is not None and len(cal.free_curvature_ref.handle_m) >= 4
    assert cal.force_index is not None and list(cal.force_index.labels) == ["insufficient", "safe", "excessive"]
    assert "vision" in stderr and "PRB search" in stderr                     # progress bar on stderr
    # version 2: the response, τ_d(f) up to 2 Hz, the wall friction and the free-tip table
    assert not cal.missing and cal.version == 2
    # 2 Hz is recorded, but there the stage's limits keep the knob within the play: counted invalid
    assert [r["freq_hz"] for r in report["delay"]] == [0.4, 1.0, 2.0]
    assert cal.delay.freqs_hz[:2] == (0.4, 1.0) and all(0.05 < d < 1.0 for d in cal.delay.delays_s)
    assert all(r["valid"] == (r["tip_amplitude_deg"] >= 1.0) for r in report["delay"])
    assert cal.wall_friction == pytest.approx(bench.tissue.friction, rel=0.2)
    assert cal.response.lag_s > 0 and 0 < cal.response.creep_frac < 1
    # the response against the bench's actuation: the wire's lag and the tip's own lag after the play
    act, r = bench.actuation, cal.response
    assert r.creep_frac == pytest.approx(act.creep_frac, abs=0.05) and r.creep_s == pytest.approx(act.creep_s, rel=0.25)
    assert r.lag_s + r.tip_lag_s + r.dead_time_s == pytest.approx(act.lag_s + act.tip_lag_s, abs=0.03)
    assert r.tip_lag_s > 0.01
    # the free-tip table against the simulator's free tip on the push branch
    push_tips = np.array([t["tip"] for r, t in zip(data["free_space"], data["truth"]["free_space"])
                          if r["direction"] == "push" and t["tip"][2] > 0.2])
    along = cal.free_tip.along(push_tips[:, 2], -math.pi / 2)
    assert np.max(np.abs(along + push_tips[:, 1])) < 0.3e-3


def test_calibration_fits_the_strain_sensor_maps_from_the_free_sweep(calibrated, session):
    out, report, _ = calibrated
    cal = load_calibration(out)
    assert cal.strain is not None and set(cal.strain) == {"top", "bottom"}
    assert report["strain"]["top"]["r2"] > 0.98                               # eq 4.1 (thesis: R² > 0.98)
    data = json.loads(session.read_text())
    # eq 4.1 against the simulator's true tip angle at every free step
    for fibre in ("top", "bottom"):
        m = cal.strain[fibre].angle_of_voltage
        err = [m.angle(r["strain_volts"][fibre]) - t["tip"][2]
               for r, t in zip(data["free_space"], data["truth"]["free_space"])]
        assert np.max(np.abs(err)) < math.radians(0.5)
        assert cal.strain[fibre].voltage_of_handle is not None                # eq 4.2, push branch


def _truth(session) -> np.ndarray:
    data = json.loads(session.read_text())
    return np.array([t["tip"] for t in data["truth"]["free_space"]] + [t["tip"] for t in data["truth"]["loaded"]])


def test_free_configuration_reproduces_free_space_tip_poses_within_1mm(session):
    # The free-space sweep alone: the chain placed on each branch's measured free shapes, read
    # back through the handle map as the slave does, against the simulator's tip poses.
    sess = load_session(session)
    free, _ = measure_session(sess)
    hmap = fit_handle_map(free)
    g = sess["geometry"]
    model, tables = fit_prb(free, [], hmap, Geometry(g["flex_length"], g["tip_length"], g["diameter"]),
                            load_bench_config().catheter.ei)
    assert set(tables) == {"push", "pull"}
    cal = Calibration("c", Geometry(g["flex_length"], g["tip_length"], g["diameter"]), model.ei,
                      PRBParams(model.gamma, model.k_theta, tables), hmap)
    err = prb_pose_errors(model, free, online_rest(cal, free), _truth(session)[:len(free)])
    assert err["tip_rmse_mm"] < 0.5 and err["angle_rmse_deg"] < 0.5


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    """A second session on the same bench (other noise, wall tilts and presses) that the
    calibration never saw."""
    return generate_session(tmp_path_factory.mktemp("held_out"), plan=PLAN, seed=11)


def test_calibration_file_prb_reproduces_all_simulated_tip_poses_within_1mm(calibrated, session, held_out):
    # The must-hold: the written file's PRB model, bent about the free configuration the
    # handle map gives for each sample's knob state (the slave's on-line use) and loaded by
    # each sample's measured force, against the simulator's tip poses of every sample (free
    # sweep both ways and the loaded samples), on the calibration's own session and on one it
    # never saw.
    out, report, _ = calibrated
    cal = load_calibration(out)
    assert set(cal.prb.rest) == {"push", "pull"}
    for sess_path in (session, held_out):
        free, loaded = measure_session(load_session(sess_path))
        truth = _truth(sess_path)
        err = prb_pose_errors(cal.model, free + loaded, online_rest(cal, free + loaded), truth)
        assert err["n"] == 31 and err["tip_rmse_mm"] < 1.0 and err["angle_rmse_deg"] < 1.0
        err = prb_pose_errors(cal.model, loaded, online_rest(cal, loaded), truth[len(free):])
        assert err["tip_rmse_mm"] < 1.0
    assert report["prb"]["tip_rmse_mm"] < 1.0 and report["prb"]["by_set"]["loaded"]["n"] == 16


def test_free_configuration_round_trips_and_is_validated(calibrated):
    out, _, _ = calibrated
    cal = load_calibration(out)
    again = from_json(to_json(cal))
    assert again.prb == cal.prb
    for table in cal.prb.rest.values():
        assert np.allclose(np.sum(table.theta, axis=1), table.phi_free)
    d = cal.to_dict()
    d["prb"]["rest"]["pull"]["theta"][0] = [9.0, 9.0, 9.0]
    with pytest.raises(ValueError, match="calibration.prb.rest.pull"):
        Calibration.from_dict(d)
    del d["prb"]["rest"]
    assert Calibration.from_dict(d).prb.rest is None                  # optional: a tip moment then


def test_human_readable_report(session, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "slave.cli", "calibrate", str(session), "-o", str(tmp_path / "c.json"),
                           "--no-progress"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "handle map (push): R²" in proc.stdout and "EI:" in proc.stdout and "PRB 3R" in proc.stdout
    assert proc.stderr == ""


@pytest.mark.parametrize("content, word", [
    ("{}", "format"),
    ('{"format": "catheter-calibration-session", "version": 7}', "version"),
    ("not json", "JSON"),
])
def test_bad_sessions_exit_2_with_one_line(tmp_path, content, word):
    bad = tmp_path / "s.json"
    bad.write_text(content)
    proc = subprocess.run([sys.executable, "-m", "slave.cli", "calibrate", str(bad), "-o", str(tmp_path / "c.json")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1 and word in proc.stderr


def test_missing_key_is_named(tmp_path, session):
    data = json.loads(session.read_text())
    del data["geometry"]["marker_offsets"]
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="session.geometry.marker_offsets"):
        load_session(bad)


def test_every_press_row_needs_a_frame_or_a_tip(tmp_path, session):
    data = json.loads(session.read_text())
    press = next(p for p in data["wall_presses"] if len(p["rows"]) > 1)
    row = press["rows"][0]                       # not the last row: each row is checked
    row.pop("frame", None)
    row.pop("tip", None)
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"rows\[0\] needs a 'frame' or a measured 'tip'"):
        load_session(bad)


def test_press_rows_must_be_in_the_order_they_were_read(tmp_path, session):
    """The force gain replays each press's knob staircase from its rows' times."""
    data = json.loads(session.read_text())
    press = next(p for p in data["wall_presses"] if len(p["rows"]) > 2)
    press["rows"][2]["t"] = press["rows"][1]["t"]
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"rows\[2\]\.t must be later than rows\[1\]\.t"):
        load_session(bad)


def test_a_version_1_session_calibrates_without_the_version_2_models(tmp_path, session):
    data = json.loads(session.read_text())
    data["version"] = 1
    for k in ("response_record", "wall_presses"):
        data.pop(k)
    old = session.parent / "session_v1.json"                 # beside its frames
    old.write_text(json.dumps(data))
    from slave.calibrate import calibrate_session
    cal, report = calibrate_session(old)
    assert cal.missing == ("response", "delay", "wall_friction") and report["missing"] == list(cal.missing)
    assert cal.free_tip is not None                           # from the free-space sweep, which v1 has
    back = from_json(to_json(cal))                            # a current file with those sections null
    assert back.version == 2 and back.response is None


def test_the_response_fit_follows_the_push_branch_past_the_pull_branch_s_range():
    """The pull branch leaves out the top of the sweep (the tip holds there after the reversal),
    so on a catheter with a wide play its range ends well below the knob's travel; the angle
    along an effective-handle record must still follow the push branch up to the knob's end and,
    after the reversal, hold until it meets the pull branch (the play operator, as on line)."""
    from shared.models.maps import HandleAngleMap, HysteresisMap
    from slave.calibrate import play_angles
    push = HandleAngleMap(a=math.radians(0.01), b=3.0, c=0.0, d0=1e-3, handle_range=(0.0, 0.021))
    pull = HandleAngleMap(a=math.radians(0.03), b=3.0, c=0.0, d0=1e-3, handle_range=(0.0, 0.0165))
    hmap = HysteresisMap(push=push, pull=pull)
    up = np.linspace(0.010, 0.021, 45)
    down = np.linspace(0.021, 0.005, 65)
    d = np.concatenate([up, down])
    phi = play_angles(hmap, d, float(push.angle(0.010)))
    np.testing.assert_allclose(phi[:up.size], push.angle(up), rtol=1e-12)
    top = float(push.angle(0.021))
    held = down[pull.angle(down) >= top]
    assert held.size > 5                                   # the play: the tip holds after the reversal
    np.testing.assert_allclose(phi[up.size:up.size + held.size], top, rtol=1e-12)
    rest = down[pull.angle(down) < top]
    np.testing.assert_allclose(phi[-rest.size:], pull.angle(rest), rtol=1e-12)


def test_press_forces_are_corrected_for_the_sensor_s_thermal_drift(tmp_path):
    """A warming force sensor (catheter2's 3-gf thermal drift, here 5 gf over 60 s) drifts by
    gram-forces over a sliding press: the session reads it with the tip off the wall before and
    after, and the fitter's press forces then match the simulator's true forces, where the
    raw readings do not."""
    from shared.units import GF
    from sim.calibration_session import wall_presses
    from sim.config import with_overrides
    from slave.calibrate import sensor_drift
    cfg = with_overrides(load_bench_config(), {"force_sensor.thermal_drift_n": 5 * GF, "force_sensor.thermal_tau_s": 60.0,
                                               "sim.step_s": 0.002, "sim.rod_period_s": 0.004})
    (tmp_path / "frames").mkdir()
    presses, truths = wall_presses(cfg, PLAN, tmp_path, seed=5)
    press, truth = presses[0], [t for t in truths[0] if t["converged"]]
    assert len(press["unloaded"]) >= 2 and all("t" in r for r in press["rows"])
    drift = sensor_drift(press)
    raw = np.array([np.subtract(r["force"], t["force"]) for r, t in zip(press["rows"], truth)]) / GF
    fixed = np.array([np.subtract(r["force"], drift(r)) - t["force"] for r, t in zip(press["rows"], truth)]) / GF
    assert np.abs(raw).max() > 1.0                  # the drift is there to take out
    assert np.abs(fixed).max() < 0.5
    assert np.allclose(sensor_drift({"rows": []})({"t": 1.0}), 0.0)     # a press without readings: as read


def test_press_free_angles_follow_the_creep_of_the_knob_s_staircase(calibrated):
    """A press row read 3 s after its knob step is not settled in the creep: the fitter's free
    angle is the map's angle at the effective handle of a staircase through the response,
    against the creep's closed form z ← h + (z − h)·exp(−Δ/τ) per interval."""
    from slave.calibrate import PRESS_MOVE_S, Measured, press_free_angles
    from slave.estimation.model import CatheterModel
    from slave.estimation.response import HandleResponse
    model = CatheterModel(load_calibration(calibrated[0]))
    beta, tau = 0.5, 2.0
    model.response = HandleResponse(lag_s=1e-4, creep_frac=beta, creep_s=tau)
    handles = np.array([12.0, 13.5, 15.0, 16.5, 18.0, 19.5]) * 1e-3
    stamps = 3.0 * np.arange(len(handles))
    rows = [Measured(h, "push", np.zeros(3), None, t=t) for h, t in zip(handles, stamps)]
    got = press_free_angles(model, rows, dt=0.002)
    z, want = handles[0], [math.nan]
    for i in range(1, len(handles)):
        z = handles[i] + (z - handles[i]) * math.exp(-(3.0 - PRESS_MOVE_S / 2) / tau)  # the step taken mid-move
        want.append(model.free_angle((1 - beta) * handles[i] + beta * z, 1))
    settled = [model.free_angle(h, 1) for h in handles]
    on_push = np.isfinite(got)
    assert on_push[-3:].all()                       # the play is taken up within a few rows
    np.testing.assert_allclose(got[on_push], np.array(want)[on_push], atol=math.radians(0.02))
    assert (np.abs(np.array(settled) - np.array(want))[on_push] > math.radians(0.3)).all()   # the creep shows


def test_the_force_gain_makes_the_model_read_the_true_force_on_a_held_out_wall(calibrated):
    """The file's force gain, fitted on the session's presses, against the simulator's truth on
    a wall the session never touched: the model given the true tip angle, free angle and force
    direction reads the true force within 1.5 % on average, closer than the PRB alone."""
    from shared.units import GF
    from sim.config import with_overrides
    from sim.scenarios.walls import HELD_OUT_WALLS
    from sim.world import World
    from slave.estimation.model import CatheterModel
    cal = load_calibration(calibrated[0])
    assert calibrated[1]["force_gain"]["rows"] >= 4 and cal.force_gain != 1.0
    model = CatheterModel(cal)
    cfg = load_bench_config()
    world = World(with_overrides(cfg, HELD_OUT_WALLS[0].overrides(cfg.tissue.point[0])), seed=7, handle0=0.014)
    ratios, prb_ratios = [], []
    for h_mm in np.arange(16.0, 21.01, 1.0):
        world.command_stage(h_mm * 1e-3)
        world.advance(world.t + 8.0)                # settled in the creep
        tr = world.truth()
        if tr.force_magnitude < 5 * GF:
            continue
        d = math.atan2(tr.contact_force[1], tr.contact_force[0])
        ratios.append(model.force(tr.tip[2], tr.free_tip_angle, d, tr.handle) / tr.force_magnitude)
        prb_ratios.append(model.prb_force(tr.tip[2], tr.free_tip_angle, d, tr.handle) / tr.force_magnitude)
    assert len(ratios) >= 3
    assert abs(np.mean(ratios) - 1.0) < 0.015
    assert abs(np.mean(ratios) - 1.0) < abs(np.mean(prb_ratios) - 1.0)


def test_the_wire_drag_is_fitted_on_the_frequency_sweep(calibrated):
    """The session's bench drags its wire (``actuation.wire_drag_s``): the fit finds a drag
    that moves the bend baseward while the knob pulls (the tip angle kept), which explains
    much of how far the tracked free tip strays from its settled pose during the sinusoids."""
    out, report, _ = calibrated
    cal = load_calibration(out)
    wd = report["wire_drag"]
    assert wd["tau_s"] > 0 and cal.prb.drag == pytest.approx(tuple(wd["drag"]))
    assert sum(cal.prb.drag) == pytest.approx(0.0, abs=1e-9) and cal.prb.drag[0] > 0 > cal.prb.drag[2]
    assert wd["tip_rmse_mm"] < 0.8 * wd["tip_rmse_without_mm"]
