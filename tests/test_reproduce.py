"""``catheter-sim reproduce`` through its real command line, on a subset of its items (the whole
quick run is a bench-sized job): the results schema, every ``pass`` recomputed from
``measured`` and ``tolerance``, thesis values from the project's data file, the report and its
figures, and spot checks of rows against the individual commands that measure them."""
import json
import math
import shlex
import subprocess
import sys

import pytest

from shared.reference import thesis_value
from sim.reproduce.rows import band, passes, row, summary, unavailable

ITEMS = ("table-2.1", "table-3.2", "sec-3.5.3", "eq-4.3", "fig-4.10", "fig-4.11", "fig-4.16", "table-5.2",
         "table-5.3", "table-5.4", "sec-5.5.3", "table-6.1", "fig-6.11", "fig-6.16", "eq-6.3", "fig-6.17")
KEYS = {"id", "what", "thesis", "measured", "unit", "tolerance", "reason", "pass", "fitted", "command"}


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_pass_follows_measured_and_tolerance():
    assert passes(1.0, {"max": 1.0}) and not passes(1.01, {"max": 1.0})
    assert passes(3.0, {"min": 2.0, "max": 4.0}) and not passes(4.5, {"min": 2.0, "max": 4.0})
    assert not passes(None, {"min": 0.0}) and not passes(math.nan, {"min": 0.0})
    r = row("x/y", "w", 1.0, 0.5, "gf", {"max": 0.4}, "why", "cmd")
    assert r["pass"] is False and r["fitted"] is False and KEYS <= set(r)
    u = unavailable("x/z", "w", 1.0, "gf", {"max": 1.0}, "why", "cmd", "setting sensors unknown")
    assert u["measured"] is None and u["pass"] is False and "sensors" in u["note"]
    assert summary([r, u])["failed"] == 2 and summary([r, u])["unmeasured"] == 1
    assert band(0.48, 0.35) == pytest.approx({"min": 0.312, "max": 0.648})


@pytest.mark.parametrize("tol", [{}, {"low": 1.0}, {"min": math.inf}, {"min": 2.0, "max": 1.0}])
def test_bad_tolerances_are_refused(tol):
    with pytest.raises(ValueError, match="tolerance"):
        row("x/y", "w", None, 1.0, "", tol, "why", "cmd")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    proc = cli("reproduce", "--quick", "--only", "table-6.1", "--only", "fig-4.10", "--only", "fig-4.11",
               "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "[" in proc.stderr and "]" in proc.stderr          # the progress bar
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    assert doc == json.loads((out / "results.json").read_text())
    return out, doc


def test_rows_follow_the_schema_and_pass_is_recomputable(results):
    _, doc = results
    rows = doc["rows"]
    assert len(rows) >= 30
    assert len({r["id"] for r in rows}) == len(rows)
    for r in rows:
        assert KEYS <= set(r), r["id"]
        assert r["id"].split("/")[0] in ITEMS
        assert set(r["tolerance"]) <= {"min", "max"} and r["tolerance"]
        assert r["pass"] == passes(r["measured"], r["tolerance"]), r["id"]
        if r["measured"] is None:
            assert r["pass"] is False and r["note"].startswith("not measured")
    s = doc["summary"]
    assert s["rows"] == len(rows) and s["passed"] + s["failed"] == len(rows)


def test_thesis_values_come_from_the_data_file(results):
    _, doc = results
    by_id = {r["id"]: r for r in doc["rows"]}
    for i, tab in enumerate(thesis_value("table6_1_frequency_response.rows")):
        f = tab[0]
        if 0.05 <= f <= 0.63:
            assert by_id[f"table-6.1/{f:g}Hz/delay_s"]["thesis"] == tab[6]
            assert by_id[f"table-6.1/{f:g}Hz/loop_width_mm"]["thesis"] == tab[2]
            assert by_id[f"table-6.1/{f:g}Hz/delay_s"]["fitted"] is True   # the bench's chain was fitted to it
    assert by_id["fig-4.10/5gf/steady_state_error_gf"]["thesis"] == thesis_value(
        "force_control_ch4.measured_feedback_steady_error_gf_below")


def test_rows_needing_a_missing_capability_are_honest(results):
    _, doc = results
    strain = [r for r in doc["rows"] if r["id"].startswith("fig-4.11/")]
    assert len(strain) == 3
    for r in strain:     # measured once the strain path exists; until then no number
        assert (r["measured"] is not None) or (r["pass"] is False and "sensors" in r["note"])


def _rerun(command: str) -> dict | list:
    args = shlex.split(command)
    assert args[0] == "catheter-sim"
    proc = cli(*args[1:])
    assert proc.returncode == 0, proc.stderr[-1000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_spot_check_rows_against_the_individual_commands(results):
    _, doc = results
    by_id = {r["id"]: r for r in doc["rows"]}
    fr = by_id["table-6.1/0.25Hz/delay_s"]
    assert fr["command"] == "catheter-sim frequency-response --freq 0.25 --json"
    [one] = _rerun(fr["command"])
    assert one["delay_s"] == pytest.approx(fr["measured"], rel=1e-9)
    rng = by_id["table-6.1/0.25Hz/phi_range_deg"]
    assert one["phi_max_deg"] - one["phi_min_deg"] == pytest.approx(rng["measured"], rel=1e-9)
    assert rng["pass"] == (rng["tolerance"]["min"] <= rng["measured"] <= rng["tolerance"]["max"])
    sw = by_id["fig-4.10/10gf/steady_state_error_gf"]
    metrics = _rerun(sw["command"])
    assert metrics["steady_state_error_gf"] == pytest.approx(sw["measured"], rel=1e-9)
    assert sw["pass"] == (metrics["steady_state_error_gf"] <= sw["tolerance"]["max"])


def test_report_shows_thesis_beside_measured_and_embeds_the_figures(results):
    out, doc = results
    md = (out / "report.md").read_text()
    assert "| id | what | thesis | measured |" in md
    assert "## Table 6.1" in md and "## Fig. 4.10" in md
    figures = [line.split("](")[1].rstrip(")") for line in md.splitlines() if line.startswith("![")]
    assert "table-6.1.png" in figures and "fig-4.10.png" in figures
    for name in figures:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert f"**{doc['summary']['passed']} of {doc['summary']['rows']} rows pass**" in md


@pytest.mark.parametrize("args,needle", [
    (["reproduce", "--out", "OUT", "--only", "table-9.9"], "table-9.9"),
    (["reproduce"], "--out"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, args, needle):
    args = [str(tmp_path / "o") if a == "OUT" else a for a in args]
    proc = cli(*args)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr
