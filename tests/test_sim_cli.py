"""``catheter-sim static-sweep`` and ``frequency-response`` through the real command line,
checked against the thesis: eq 3.12's shape (§6.3.1) and Table 6.1's tolerances (§6.3.2)."""
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import curve_fit

from sim.identify import REFERENCE, TABLE6_1, table6_1

TABLE_ROWS = [r for r in table6_1() if 0.05 <= r["freq_hz"] <= 0.63]


def run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_table_6_1_is_the_project_data_file():
    assert REFERENCE.is_file()                       # inside the package, never beside the checkout
    assert table6_1(REFERENCE) == table6_1()
    assert len(TABLE6_1) == 8 and TABLE6_1[3] == (0.25, 0.25, 3.64, 48.66, 42.86, 80.39, 0.48)   # thesis row 0.25 Hz


def test_static_sweep_json_has_the_eq_3_12_shape():
    out = run_cli("static-sweep", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {"handle_mm", "tip_angle_deg", "direction"}
    d, a = np.array(data["handle_mm"]), np.array(data["tip_angle_deg"])
    push = np.array([s == "push" for s in data["direction"]])
    assert set(data["direction"]) == {"push", "pull"} and len(d) == len(a) == len(push)
    assert np.all(a[push & (d <= 8.0)] < 15.0)             # little bending below ~8 mm
    assert a[push][-1] > 90.0                              # beyond 90 deg at 21 mm
    model = lambda x, k, b, c: k * (x + 1.0) ** b + c      # eq 3.12: a (d + 1)^b + c
    popt, _ = curve_fit(model, d[push], a[push], p0=(0.01, 3.5, 0.0), maxfev=20000)
    r2 = 1 - np.sum((a[push] - model(d[push], *popt)) ** 2) / np.sum((a[push] - a[push].mean()) ** 2)
    assert r2 > 0.99 and popt[1] > 2.0
    pull = dict(zip(d[~push], a[~push]))
    assert max(pull[x] - y for x, y in zip(d[push], a[push]) if x in pull) > 5.0   # push/pull hysteresis


@pytest.fixture(scope="module")
def response():
    freqs = [str(r["freq_hz"]) for r in TABLE_ROWS]
    out = run_cli("frequency-response", "--freq", *freqs, "--json", timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_frequency_response_meets_table_6_1_tolerances(response):
    keys = {"freq_hz", "tip_freq_hz", "loop_width_mm", "path_length_mm", "phi_min_deg", "phi_max_deg", "delay_s"}
    assert len(response) == len(TABLE_ROWS)
    for sim, tab in zip(response, TABLE_ROWS):
        assert set(sim) == keys
        assert sim["freq_hz"] == pytest.approx(tab["freq_hz"])
        assert sim["tip_freq_hz"] == pytest.approx(tab["freq_hz"], rel=0.05)        # F_t ≈ F_a
        assert abs(sim["delay_s"] / tab["delay_s"] - 1) <= 0.35, (tab["freq_hz"], sim["delay_s"])
        rng_sim = sim["phi_max_deg"] - sim["phi_min_deg"]
        rng_tab = tab["phi_max_deg"] - tab["phi_min_deg"]
        assert abs(rng_sim / rng_tab - 1) <= 0.25, (tab["freq_hz"], rng_sim)
        # LW does not depend on F_a (thesis §6.3.2): the loop stays ~4 mm wide on every row
        assert abs(sim["loop_width_mm"] / tab["loop_width_mm"] - 1) <= 0.25, (tab["freq_hz"], sim["loop_width_mm"])


def test_frequency_response_trends_follow_the_thesis(response):
    ranges = [r["phi_max_deg"] - r["phi_min_deg"] for r in response]
    paths = [r["path_length_mm"] for r in response]
    assert ranges[0] > ranges[-1] and paths[0] > paths[-1]   # faster: shorter path, smaller range
    lw = np.array([r["loop_width_mm"] for r in response])
    assert np.all(lw >= 0.0) and 1.0 <= lw[:4].mean() <= 6.0   # a position loop of millimetres
    assert np.ptp(lw) < 0.5 * lw.mean()                        # ... whose width hardly depends on F_a


@pytest.mark.parametrize("args,needle", [
    (["frequency-response", "--json"], "--freq"),
    (["frequency-response", "--freq", "-1", "--json"], "--freq"),
    (["frequency-response", "--freq", "abc"], "invalid float"),
    (["frequency-response", "--freq", "0.1", "--window-s", "0"], "--window-s"),
    (["static-sweep", "--set", "tissue.nonsense=1"], "tissue.nonsense"),
    (["static-sweep", "--set", "actuation.max_speed=-1"], "actuation.max_speed"),
    (["static-sweep", "--set", "oops"], "key=value"),
    (["static-sweep", "--step-mm", "0"], "--step-mm"),
    (["static-sweep", "--config", "/nonexistent/bench.json"], "nonexistent"),
])
def test_bad_arguments_exit_2_with_one_line(args, needle):
    out = run_cli(*args)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]
    assert out.stdout == ""
