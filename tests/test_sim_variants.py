"""Named bench variants: the loader, ``--bench NAME`` on the commands, and a sane free-space
sweep and frequency response from each (the thesis' bench behaviour: the tip bends from
near straight to tens of degrees over the knob travel, lags the knob, follows its frequency)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from sim.config import BENCHES, differences, load_bench, load_bench_config
from sim.experiments import frequency_response, static_sweep


def test_the_default_bench_by_name_is_the_versioned_default():
    assert load_bench("default") == load_bench_config()


def test_an_unknown_bench_name_lists_the_names():
    with pytest.raises(ValueError, match="known: default, catheter2, fr8, worn"):
        load_bench("7fr")


@pytest.mark.parametrize("name,keys", [
    ("catheter2", {"catheter.ei", "catheter.ramp_length", "catheter.plateau_end", "camera.out_of_plane_deg",
                   "force_sensor.thermal_drift_n"}),
    ("fr8", {"catheter.diameter", "catheter.ei", "tissue.model", "tissue.side_contact"}),
    ("worn", {"actuation.play_tip_mm", "actuation.wire_friction", "actuation.wire_hysteresis_mm",
              "actuation.sheath_static_ratio", "actuation.wear_slack_mm_per_m"}),
])
def test_each_variant_switches_on_its_effects_and_keeps_the_wall(name, keys):
    diff = differences(load_bench(name), load_bench("default"))
    assert keys <= set(diff)
    assert "tissue.point" not in diff and "tissue.normal" not in diff
    assert load_bench(name).version == load_bench("default").version


def test_the_default_bench_has_every_new_effect_off():
    c = load_bench("default")
    assert c.actuation.wire_hysteresis_mm == 0 and c.actuation.sheath_static_ratio == 1
    assert c.actuation.sheath_elements == 1 and c.actuation.wear_slack_mm_per_m == 0
    assert c.tissue.model == "wall" and not c.tissue.side_contact
    assert c.camera.out_of_plane_deg == 0 and c.force_sensor.thermal_drift_n == 0


@pytest.mark.parametrize("name", BENCHES)
def test_each_variant_gives_a_sane_free_space_sweep(name):
    r = static_sweep(load_bench(name), step_mm=3.0)
    h, a, d = np.array(r["handle_mm"]), np.array(r["tip_angle_deg"]), r["direction"]
    push = np.array([x == "push" for x in d])
    assert a[0] < 2.0 and a[-1] < 15.0                          # near straight at the knob's rest
    assert np.all(np.diff(a[push]) >= -1e-9)                    # bends monotonically when pushed
    assert 30.0 < a.max() < 130.0
    for hh in (9.0, 15.0):                                      # released, it trails the push branch
        on_push = a[push][h[push] == hh][0]
        on_pull = a[~push][h[~push] == hh][0]
        assert on_pull >= on_push - 0.5


@pytest.fixture(scope="module")
def responses():
    return {name: frequency_response(load_bench(name), [0.25], window_s=8.0)[0] for name in BENCHES}


@pytest.mark.parametrize("name", BENCHES)
def test_each_variant_gives_a_sane_frequency_response(responses, name):
    r = responses[name]
    assert r["tip_freq_hz"] == pytest.approx(0.25, rel=0.05)    # the tip follows the knob's frequency
    assert 0.05 < r["delay_s"] < 1.5                           # behind the command
    assert r["phi_max_deg"] - r["phi_min_deg"] > 15.0
    assert 0.2 < r["loop_width_mm"] < 15.0 and 10.0 < r["path_length_mm"] < 200.0


def test_the_worn_catheter_bends_less_than_the_new_one(responses):
    assert responses["worn"]["phi_max_deg"] < responses["default"]["phi_max_deg"] - 3.0


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=300)


def test_bench_option_selects_a_variant_on_the_command_line():
    new = _cli("static-sweep", "--step-mm", "7", "--json")
    worn = _cli("static-sweep", "--step-mm", "7", "--json", "--bench", "worn")
    assert new.returncode == 0 and worn.returncode == 0
    a_new = json.loads(new.stdout)["tip_angle_deg"]
    a_worn = json.loads(worn.stdout)["tip_angle_deg"]
    assert max(a_worn) < max(a_new)


@pytest.mark.parametrize("command", [["static-sweep"], ["frequency-response", "--freq", "0.25"],
                                     ["scenario", "static-wall"], ["render", "--handle-mm", "10", "--out", "x.png"], ["demo"], ["bench"]])
def test_an_unknown_bench_name_is_a_one_line_error(command):
    out = _cli(*command, "--bench", "nope")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "catheter2" in lines[0] and "worn" in lines[0]
