"""Closed-loop scenarios, shortened to keep the suite fast (the full-length figures are in the
report); every check is against the simulator's ground truth."""
import json
import subprocess
import sys

import pytest

from sim.scenarios import SCENARIOS, run_scenario
from sim.scenarios.metrics import KEYS


def test_static_wall_measured_feedback_regulates_the_true_force():
    out = run_scenario("static-wall", ["setpoint_gf=15", "duration_s=6", "feedback=measured"])
    assert set(KEYS) <= set(out)
    assert out["steady_state_error_gf"] <= 0.5
    assert out["overshoot_gf"] <= 3.0
    assert out["settling_s"] is not None and out["settling_s"] <= 3.0
    assert out["contact_detect_force_gf"] is not None  # ≤ 1 gf on a slow approach: test_estimation_force
    assert out["faults"] == []
    assert out["rod_solves_failed"] == 0     # every recorded bench state an equilibrium


def test_static_wall_estimated_feedback_through_the_camera_path():
    out = run_scenario("static-wall", ["setpoint_gf=10", "duration_s=7", "feedback=estimated"])
    assert out["steady_state_error_gf"] <= 1.5


def test_angle_track_compensation_beats_the_plain_map():
    on = run_scenario("angle-track", ["duration_s=14", "eval_s=6"])
    off = run_scenario("angle-track", ["duration_s=14", "eval_s=6", "compensation=off"])
    assert on["rms_angle_error_deg"] <= 3.0
    assert off["rms_angle_error_deg"] > 2.0 * on["rms_angle_error_deg"]


def test_moving_wall_keeps_contact_and_raises_the_fti():
    out = run_scenario("moving-wall", ["duration_s=16", "eval_s=8"])
    assert out["in_band_frac"] >= 0.8
    assert out["contact_loss_frac"] <= 0.05
    assert out["max_force_gf"] <= 60.0
    assert out["fti_ratio"] >= 2.0
    assert out["freq_est_hz"] == pytest.approx(0.37, rel=0.03)
    # the fair baseline: a fixed handle with the same mean force gives the same FTI (a mean
    # times a duration) but a less steady force than the controlled run
    assert out["fti_ratio_equal_mean"] == pytest.approx(1.0, abs=0.05)
    assert out["rms_error_equal_mean_gf"] > out["rms_error_gf"]
    assert out["force_est_valid_frac"] is not None and 0.0 <= out["force_est_valid_frac"] <= 1.0


def test_moving_wall_on_rendered_frames_measures_the_tissue_and_compensation_still_helps():
    """vision=on: the tissue's frequency and motion come from its marker in rendered frames."""
    common = ["duration_s=13", "eval_s=8", "baseline=off", "vision=on"]
    on = run_scenario("moving-wall", common)
    off = run_scenario("moving-wall", common + ["compensation=off"])
    assert on["freq_est_hz"] == pytest.approx(0.37, rel=0.03)
    assert on["rms_error_gf"] < off["rms_error_gf"]
    assert on["faults"] == [] and off["faults"] == []


def test_unknown_setting_is_a_value_error():
    with pytest.raises(ValueError, match="unknown setting"):
        run_scenario("static-wall", ["nonsense=1"])
    with pytest.raises(ValueError, match="feedback"):
        run_scenario("static-wall", ["feedback=psychic", "duration_s=1"])


def test_cli_prints_one_json_line_and_rejects_bad_input():
    ok = subprocess.run([sys.executable, "-m", "sim.cli", "scenario", "static-wall", "--set", "duration_s=2",
                         "--json", "--quiet"], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    lines = ok.stdout.strip().splitlines()
    assert len(lines) == 1 and set(KEYS) <= set(json.loads(lines[0]))
    bad = subprocess.run([sys.executable, "-m", "sim.cli", "scenario", "static-wall", "--set", "seed=x", "--json"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert set(SCENARIOS) == {"static-wall", "angle-track", "moving-wall", "freq-step", "cardiac", "free-sweep"}


def test_the_force_range_on_line_matches_the_truth_on_a_fast_moving_wall():
    """Issue 12 (eq 5.11's ranges): on the 5 mm / 1 Hz moving wall held at 17 gf, rendered
    frames through the slave's vision and the estimate fed back, the range of the estimate
    matches the true force's range over ≥ 0.9 of the contact time in each range reached; the
    truth is the simulator's force at each estimate's frame time. 17 gf, near the 15 gf
    boundary, so that the ripple takes the force into both ranges (held at 20 gf, the
    compensated force stays above 15 gf)."""
    out = run_scenario("moving-wall", ["feedback=estimated", "tissue.freq_hz=1.0", "tissue.amplitude_mm=5",
                                       "setpoint_gf=17", "vision=true", "baseline=false", "compensation=true"])
    match = out["force_range_match"]
    assert match["insufficient"] is not None and match["insufficient"] >= 0.9, match
    assert match["safe"] >= 0.9, match
    assert out["force_est_rmse_gf"] <= 1.5 and out["faults"] == []


def test_a_set_up_with_rendered_frames_gives_the_slave_its_camera_s_tip_noise():
    from sim.scenarios.setup import RENDERED_TIP_SIGMA, default_bench, slave_config
    from slave.config import Estimation
    cfg = default_bench()
    assert slave_config(cfg).estimation.tip_position_sigma == Estimation().tip_position_sigma
    assert slave_config(cfg, vision=True).estimation.tip_position_sigma == RENDERED_TIP_SIGMA
    mine = slave_config(cfg, overrides={"estimation.tip_position_sigma": 1e-4}, vision=True)
    assert mine.estimation.tip_position_sigma == 1e-4                     # an override still wins
