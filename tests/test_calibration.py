"""Calibration file: versioned JSON, round trip, validation with the key named."""
import json
import math

import numpy as np
import pytest

from shared.calibration import (V2_SECTIONS, Calibration, CurvatureReference, DelayTable, ForceIndexModel,
                                FreeTipTable, ResponseParams, default_calibration, from_json, load_calibration,
                                save_calibration, to_json)
from shared.models.maps import HandleVoltageMap, StrainFiber, VoltageAngleMap


def _full():
    base = default_calibration("cath7")
    strain = {"top": StrainFiber(VoltageAngleMap.thesis_example("top"), HandleVoltageMap.thesis_example("top")),
              "bottom": StrainFiber(VoltageAngleMap.thesis_example("bottom"))}
    return Calibration(
        catheter_id="cath7", geometry=base.geometry, ei=base.ei, prb=base.prb, handle_map=base.handle_map,
        strain=strain,
        free_curvature_ref=CurvatureReference(handle_m=(0.0, 0.01, 0.02), mean_curvature_per_m=(0.0, 9.5, 24.0)),
        force_index=ForceIndexModel(labels=("I", "S", "E"), means=(0.1, 0.4, 0.8), stds=(0.05, 0.1, 0.1)),
        response=ResponseParams(lag_s=0.12, creep_frac=0.45, creep_s=2.2, dead_time_s=0.03, fit_rmse=0.01),
        delay=DelayTable(freqs_hz=(0.1, 0.63, 2.0), delays_s=(1.2, 0.3, 0.25)),
        wall_friction=0.3,
        free_tip=FreeTipTable(phi_free=(0.2, 0.6, 1.0), x=(0.07, 0.066, 0.058), y=(0.012, 0.034, 0.052)),
        source="test")


def test_round_trip_through_file(tmp_path):
    cal = _full()
    path = tmp_path / "cal.json"
    save_calibration(cal, path)
    back = load_calibration(path)
    assert back == cal
    doc = json.loads(path.read_text())
    assert doc["version"] == 2 and doc["geometry"]["flex_length"] == 0.065
    assert doc["delay"] == {"freqs_hz": [0.1, 0.63, 2.0], "delays_s": [1.2, 0.3, 0.25]} and doc["wall_friction"] == 0.3
    assert back.delay.delay(0.365) == pytest.approx(0.75) and back.delay.delay(5.0) == pytest.approx(0.25)
    assert back.free_tip.along(0.4, -np.pi / 2) == pytest.approx(-0.023)   # -y, interpolated
    assert back.free_tip.along(1.2, 0.0) == pytest.approx(0.054)           # extended linearly past the end
    assert back.free_curvature_ref.at(0.015) == pytest.approx(16.75)
    assert not list(tmp_path.glob(".cal.json.*"))            # atomic write left no temp file


def test_model_from_calibration_uses_geometry():
    cal = default_calibration()
    m = cal.model
    assert m.length == 0.065 and m.rigid_tip == 0.015 and m.ei == cal.ei
    phi = cal.free_angle(0.012)
    assert m.forward(0.0, 0.0, rest=cal.rest_angles(phi))[2] == pytest.approx(phi, abs=1e-12)
    # without a measured free configuration the actuation is a tip moment
    assert np.allclose(m.forward(0.03, -0.1, rest=cal.rest_angles(phi)),
                       m.forward(0.03, -0.1, m.actuation_moment(phi)), atol=1e-12)


def _with_rest(cal, rest):
    d = cal.to_dict()
    d["prb"]["rest"] = rest
    return Calibration.from_dict(d)


PUSH = {"phi_free": [0.0, 0.5, 1.5], "theta": [[0.0, 0.0, 0.0], [0.1, 0.2, 0.2], [0.2, 0.8, 0.5]]}


def test_measured_free_configuration_round_trips_and_interpolates():
    cal = _with_rest(default_calibration(), {"push": PUSH})
    again = from_json(to_json(cal))
    assert again.prb == cal.prb and again.prb.rest["push"].phi_free == (0.0, 0.5, 1.5)
    # between rows: linear in each joint, and the angles still add up to the tip angle
    assert np.allclose(cal.rest_angles(1.0), [0.15, 0.5, 0.35])
    phis = np.array([0.25, 1.2, 1.5])
    assert np.allclose(cal.rest_angles(phis).sum(axis=-1), phis)
    # beyond the end: the last row plus the remainder spread like a tip moment
    spread = (1 / np.array(cal.prb.k_theta)) / np.sum(1 / np.array(cal.prb.k_theta))
    assert np.allclose(cal.rest_angles(1.7), np.array([0.2, 0.8, 0.5]) + 0.2 * spread)
    # the pull branch falls back to the push table when the file has none of its own
    assert np.allclose(cal.rest_angles(1.0, "pull"), cal.rest_angles(1.0, "push"))
    with pytest.raises(ValueError, match="direction"):
        cal.rest_angles(1.0, "sideways")


@pytest.mark.parametrize("rest, where", [
    ({"push": {**PUSH, "phi_free": [0.0, 0.5, 0.4]}}, "calibration.prb.rest.push.*increasing"),
    ({"push": {**PUSH, "theta": [[0.0, 0.0, 0.0], [0.1, 0.2, 0.3], [0.2, 0.8, 0.5]]}}, "calibration.prb.rest.push.*sum"),
    ({"push": {**PUSH, "theta": [[0.0, 0.0], [0.1, 0.2], [0.2, 0.8]]}}, "calibration.prb.rest.push.*theta"),
    ({"push": {"phi_free": [0.0, 0.5]}}, "calibration.prb.rest.push: missing theta"),
    ({"sideways": PUSH}, "calibration.prb.rest: unknown sideways"),
    ({}, "calibration.prb.rest must name"),
])
def test_bad_free_configuration_is_named(rest, where):
    with pytest.raises(ValueError, match=where):
        _with_rest(default_calibration(), rest)


def test_force_index_vector_means():
    fi = ForceIndexModel(labels=["I", "S"], means=[[0.1, 0.2], [0.5, 0.6]], stds=[[0.01, 0.02], [0.03, 0.04]])
    assert ForceIndexModel.from_dict(fi.to_dict(), "fi") == fi
    with pytest.raises(ValueError, match="stds"):
        ForceIndexModel(labels=["I", "S"], means=[0.1, 0.2], stds=[0.1, -1.0])


@pytest.mark.parametrize("mutate, needle", [
    (lambda d: d.pop("ei"), "calibration: missing ei"),
    (lambda d: d.update(ei=-1.0), "calibration.ei"),
    (lambda d: d.update(version=7), "calibration.version"),
    (lambda d: d.pop("delay"), "calibration: missing delay"),
    (lambda d: d["response"].update(creep_frac=1.5), "calibration.response: creep_frac"),
    (lambda d: d["delay"].update(freqs_hz=[0.1, 0.1, 2.0]), "calibration.delay: freqs_hz"),
    (lambda d: d.update(wall_friction=-0.1), "calibration.wall_friction"),
    (lambda d: d.update(force_gain=0.3), "calibration.force_gain"),
    (lambda d: d.update(force_gain=True), "calibration.force_gain"),
    (lambda d: d["free_tip"].update(y=[0.0]), "calibration.free_tip"),
    (lambda d: d.update(colour="red"), "calibration: unknown colour"),
    (lambda d: d["geometry"].update(diameter=0.0), "calibration.geometry: diameter"),
    (lambda d: d["prb"].update(k_theta=[1.0, 2.0]), "calibration.prb: k_theta"),
    (lambda d: d["handle_map"]["push"].update(b="x"), "calibration.handle_map.push"),
    (lambda d: d["free_curvature_ref"].update(handle_m=[0.0, 0.0, 0.01]), "calibration.free_curvature_ref"),
    (lambda d: d["force_index"].update(labels=["I", "I", "E"]), "calibration.force_index: labels"),
    (lambda d: d["strain"].update(left={}), "calibration.strain: unknown left"),
])
def test_validation_names_the_key(mutate, needle):
    d = _full().to_dict()
    mutate(d)
    with pytest.raises(ValueError) as exc:
        Calibration.from_dict(d)
    assert needle in str(exc.value)


def test_load_rejects_bad_files(tmp_path):
    p = tmp_path / "c.json"
    p.write_text('{"version": 1, "ei": NaN}')
    with pytest.raises(ValueError, match="NaN"):
        load_calibration(p)
    p.write_text("not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_calibration(p)
    with pytest.raises(FileNotFoundError):
        load_calibration(tmp_path / "missing.json")
    with pytest.raises(ValueError, match="cal"):
        save_calibration({"version": 1}, p)


def test_free_angle_push_pull_vectorised():
    cal = default_calibration()
    h = np.linspace(0.0, 0.02, 5)
    assert np.allclose(cal.free_angle(h, "push"), cal.free_angle(h, "pull"))


def test_tip_compliance_round_trips_and_is_validated():
    from shared.calibration import TipComplianceModel
    ranges = ForceIndexModel(labels=["insufficient", "safe", "excessive"], means=[0.07, 0.25, 0.5], stds=[0.04, 0.06, 0.1])
    d = default_calibration().to_dict()
    d["tip_compliance"] = TipComplianceModel(3.3e-3, 4.9, 500.0, ranges).to_dict()
    cal = Calibration.from_dict(d)
    assert from_json(to_json(cal)).tip_compliance == cal.tip_compliance
    d["tip_compliance"]["bending_per_nm2"] = 0.0
    with pytest.raises(ValueError, match="calibration.tip_compliance.*bending_per_nm2"):
        Calibration.from_dict(d)
    d["tip_compliance"] = {"slip_m_per_n": 1e-3}
    with pytest.raises(ValueError, match="calibration.tip_compliance: missing"):
        Calibration.from_dict(d)
    d["tip_compliance"] = None
    assert Calibration.from_dict(d).tip_compliance is None            # optional


def test_a_file_with_the_earlier_pull_link_set_still_loads():
    d = default_calibration().to_dict()
    d["prb"]["pull"] = {"gamma": [0.03, 0.7, 0.03, 0.24], "k_theta": [4.9, 765.0, 1.7]}
    with pytest.warns(UserWarning, match="calibration.prb.pull .* ignored"):
        cal = Calibration.from_dict(d)
    assert cal.prb.rest is None and "pull" not in cal.to_dict()["prb"]


def test_an_older_file_loads_and_names_what_it_lacks(tmp_path):
    d = _full().to_dict()
    for k in V2_SECTIONS:
        d.pop(k)
    d["version"] = 1
    path = tmp_path / "old.json"
    path.write_text(json.dumps(d))
    with pytest.warns(UserWarning, match="version-1 file has no response, delay, wall_friction, free_tip"):
        cal = load_calibration(path)
    assert cal.version == 1 and cal.missing == V2_SECTIONS and cal.prb == _full().prb
    # the slave runs on it, without those models
    from slave.estimation.model import CatheterModel
    m = CatheterModel(cal)
    assert m.response.lag_s == 0.0 and m.wall_friction == 0.0 and m.measured_free_position(0.5, 0.0) is None


def test_the_force_gain_round_trips_defaults_to_1_and_scales_the_model_s_force():
    from dataclasses import replace
    from slave.estimation.model import CatheterModel
    d = _full().to_dict()
    d.pop("force_gain")
    assert Calibration.from_dict(d).force_gain == 1.0            # a file from before the gain
    cal = replace(_full(), force_gain=0.9)
    assert from_json(to_json(cal)).force_gain == 0.9
    m, m1 = CatheterModel(cal), CatheterModel(_full())
    phi_free = m.free_angle(0.015, 1)
    f1 = m1.force(phi_free - 0.05, phi_free, -np.pi / 2, 0.015)
    assert math.isfinite(f1) and m.force(phi_free - 0.05, phi_free, -np.pi / 2, 0.015) == pytest.approx(0.9 * f1)
    assert m.prb_force(phi_free - 0.05, phi_free, -np.pi / 2, 0.015) == pytest.approx(f1)


def test_a_current_file_must_name_every_section():
    d = _full().to_dict()
    d.pop("free_tip")
    with pytest.raises(ValueError, match="calibration: missing free_tip"):
        Calibration.from_dict(d)
    d["free_tip"] = None                                  # present but null: no such model
    assert Calibration.from_dict(d).free_tip is None


def test_the_wire_drag_round_trips_is_optional_and_validated():
    from dataclasses import replace
    from shared.calibration import PRBParams
    from slave.estimation.model import CatheterModel
    base = _full()
    cal = replace(base, prb=PRBParams(base.prb.gamma, base.prb.k_theta, base.prb.rest, (0.1, 0.03, -0.13)))
    again = from_json(to_json(cal))
    assert again.prb.drag == (0.1, 0.03, -0.13) and again == cal
    d = cal.to_dict()
    assert d["prb"]["drag"] == [0.1, 0.03, -0.13]
    del d["prb"]["drag"]
    assert Calibration.from_dict(d).prb.drag is None                  # a file from before the drag
    assert CatheterModel(Calibration.from_dict(d)).drag is None
    for bad, needle in (([0.1, 0.03, -0.1], "sum to 0"), ([0.1, -0.1], "three"), ([0.1, math.nan, -0.1], "finite")):
        d["prb"]["drag"] = bad
        with pytest.raises(ValueError, match=f"calibration.prb.*{needle}"):
            Calibration.from_dict(d)
