"""Every bench variant through the real path: a calibration session recorded on the variant
through its own sensors, fitted by ``catheter-slave calibrate``'s code, and the slave on that
file regulating a sensorless force on the variant's wall. Figures are checked against the
simulator's truth for being there, finite and earned by a run whose every rod solve converged;
how good they are per variant is ``bench/robustness.py``'s table."""
from __future__ import annotations

import math

import pytest

from sim.config import BENCHES, differences, load_bench, with_overrides
from sim.scenarios import run_scenario
from sim.scenarios.effects import EFFECTS, effect_off, effects_on

FIGURES = ("steady_state_error_gf", "rms_error_gf", "max_force_gf", "mean_force_gf", "in_band_frac",
           "force_est_rmse_gf", "force_est_valid_frac", "contact_detect_force_gf")


@pytest.mark.parametrize("bench", BENCHES)
def test_a_short_static_wall_on_each_variant_converges_with_finite_figures(bench):
    out = run_scenario("static-wall", ["setpoint_gf=8", "feedback=estimated", "duration_s=5", "eval_s=1.5"],
                       bench=bench)
    assert out["bench"] == bench
    for key in FIGURES:
        assert isinstance(out[key], float) and math.isfinite(out[key]), (key, out[key])
    assert out["rod_solves_failed"] == 0
    assert out["faults"] == []
    assert out["contact_flagged"]
    assert out["force_est_valid_frac"] > 0.5          # invalid estimates are counted, not dropped
    assert 2.0 < out["mean_force_gf"] < 16.0          # it found the wall and pressed on it, near 8 gf
    assert out["max_force_gf"] < 40.0


def test_each_effect_switches_off_to_the_default_bench():
    default = load_bench("default")
    for bench in BENCHES:
        for effect in effects_on(bench):
            off = with_overrides(load_bench(bench), effect_off(effect))
            assert not set(differences(off, default)) & set(EFFECTS[effect])
    assert effects_on("default") == []
    assert set(effects_on("worn")) >= {"wire_hysteresis", "sheath_stick_slip", "wear_drift"}
    with pytest.raises(ValueError, match="unknown"):
        effect_off("gremlins")


def test_the_worn_catheter_s_scenario_wall_makes_25_gf_reachable_where_the_standard_wall_does_not():
    """The worn catheter's knob cannot press 25 gf on the 26-mm wall; its scenarios run on the
    wall of ``BENCH_WALLS``, where the full travel gives more (the plant's truth, no slave)."""
    from sim.scenarios import defaults, variant_bench
    from sim.scenarios.setup import bench_with_wall, full_travel_force_gf
    from sim.scenarios.walls import BENCH_WALLS, SCENARIO_WALLS, scenario_wall
    worn = with_overrides(variant_bench("worn"), {"sim.step_s": 0.002, "sim.rod_period_s": 0.004})
    standard, own = SCENARIO_WALLS["static-wall"], BENCH_WALLS["worn"]
    assert scenario_wall("static-wall", "worn") == own and scenario_wall("static-wall", "fr8") == standard
    for name in ("static-wall", "moving-wall", "cardiac", "freq-step"):
        assert defaults(name, "worn")["wall_y_mm"] == own.y_mm
        assert defaults(name)["wall_y_mm"] == standard.y_mm
    assert full_travel_force_gf(bench_with_wall(worn, standard.y_mm * 1e-3), speed=0.002) < 22.0
    assert full_travel_force_gf(bench_with_wall(worn, own.y_mm * 1e-3), speed=0.002) > 1.1 * 25.0
