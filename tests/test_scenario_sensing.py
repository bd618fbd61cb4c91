"""Sensing closed around the simulated bench: the optical strain sensor path (thesis Figs 4.9,
4.11: camera off, force from the strain angle) and contact detection under fast knob sweeps,
checked against the simulator's truth."""
import pytest

from sim.scenarios import run_scenario


@pytest.mark.parametrize("setpoint_gf", [5, 15])
def test_strain_only_regulation_detects_touch_and_holds_the_force(setpoint_gf):
    out = run_scenario("static-wall", [f"setpoint_gf={setpoint_gf}", "feedback=estimated", "sensors=strain"])
    assert out["faults"] == []
    assert out["contact_detect_force_gf"] is not None and out["contact_detect_force_gf"] < 1.0
    assert out["steady_state_error_gf"] <= 1.0
    assert out["strain_angle_max_err_deg"] < 0.5


def test_camera_and_strain_fused_regulate_and_unknown_sensors_refused():
    out = run_scenario("static-wall", ["setpoint_gf=10", "duration_s=7", "feedback=estimated",
                                       "sensors=camera+strain"])
    assert out["faults"] == [] and out["steady_state_error_gf"] <= 1.0
    with pytest.raises(ValueError, match="sensors"):
        run_scenario("static-wall", ["sensors=sonar", "duration_s=1"])


def test_no_false_contact_over_a_minute_of_fast_free_space_sweeps():
    out = run_scenario("free-sweep", ["duration_s=60", "speeds_mm_s=10,15,20"])
    assert out["faults"] == [] and out["true_contact_frac"] == 0.0
    assert out["sweeps"] >= 50
    assert out["false_contact_episodes"] == 0 and out["false_contact_frac"] == 0.0
