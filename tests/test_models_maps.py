"""Fitted maps: eq 3.12 handle → angle (push/pull), eqs 4.1/4.2 strain sensor."""
import math

import numpy as np
import pytest

from shared.models.maps import (FitReport, HandleAngleMap, HandleVoltageMap, HysteresisMap,
                                VoltageAngleMap)

RNG = np.random.default_rng(7)


def test_thesis_eq_3_12_constants_in_si():
    m = HandleAngleMap.thesis_example()
    # eq 3.12 in its own units: phi_deg = 0.0144 (d_mm + 1)^3.535 + 1.256
    for d_mm in (0.0, 5.0, 13.0, 21.0):
        want = 0.0144 * (d_mm + 1) ** 3.535 + 1.256
        assert math.degrees(m.angle(d_mm * 1e-3)) == pytest.approx(want, rel=1e-12)


def test_fit_recovers_known_power_law_and_reports_goodness():
    d = np.linspace(0.0, 0.02, 41)
    a, b, c = math.radians(0.02), 3.1, math.radians(4.0)
    phi = a * (d / 1e-3 + 1) ** b + c
    m = HandleAngleMap.fit(d, phi)
    assert (m.a, m.b, m.c) == pytest.approx((a, b, c), rel=1e-6)
    assert m.report.r2 == pytest.approx(1.0, abs=1e-12) and m.report.rmse < 1e-9
    noisy = HandleAngleMap.fit(d, phi + RNG.normal(0, math.radians(0.5), d.size))
    assert 0.99 < noisy.report.r2 < 1.0
    assert noisy.report.rmse == pytest.approx(math.radians(0.5), rel=0.35)


def test_inverse_round_trip_and_range_errors():
    m = HandleAngleMap.thesis_example()
    d = np.linspace(0.0, 0.021, 50)
    assert np.allclose(m.inverse(m.angle(d)), d, atol=1e-12)
    lo, hi = m.angle_range
    with pytest.raises(ValueError, match="phi"):
        m.inverse(hi + 0.1)
    assert m.inverse(hi + 0.1, clip=True) == pytest.approx(0.021)
    with pytest.raises(ValueError, match="phi"):
        m.inverse(float("nan"))


def test_hysteresis_branches_and_play_operator():
    d = np.linspace(0.0, 0.02, 30)
    # friction makes the tip lag the knob: pushing runs on the lower branch, pulling on the upper
    push = HandleAngleMap(a=0.0001, b=3.2, c=-0.05, handle_range=(0, 0.02))
    pull = HandleAngleMap(a=0.0001, b=3.2, c=0.05, handle_range=(0, 0.02))
    h = HysteresisMap.fit(np.r_[d, d], np.r_[push.angle(d), pull.angle(d)], ["push"] * 30 + ["pull"] * 30)
    assert h.width() == pytest.approx(0.10, abs=1e-6)
    assert h.angle(0.01, "push") == pytest.approx(push.angle(0.01), abs=1e-9)
    assert h.angle(0.01, -1) == pytest.approx(pull.angle(0.01), abs=1e-9)
    assert h.inverse(push.angle(0.012), "push") == pytest.approx(0.012, abs=1e-9)
    # play operator: pushing from relaxed to 15 mm ends on the push branch
    phi = h.step(0.015, float(push.angle(0.0)))
    assert phi == pytest.approx(push.angle(0.015))
    held = h.step(0.0147, phi)                  # reversing 0.3 mm: inside the loop, angle held
    assert held == pytest.approx(phi)
    assert h.step(0.005, held) == pytest.approx(pull.angle(0.005))   # then the pull branch takes over
    with pytest.raises(ValueError, match="direction"):
        h.angle(0.01, "sideways")


def test_strain_sensor_linear_and_cubic_maps():
    top = VoltageAngleMap.thesis_example("top")
    assert math.degrees(top.angle(2.0)) == pytest.approx(-36.12 * 2 + 136.7)
    v = np.linspace(1.5, 3.5, 20)
    fitted = VoltageAngleMap.fit(v, top.angle(v) + RNG.normal(0, 0.005, v.size))
    assert fitted.slope == pytest.approx(top.slope, rel=0.02)
    assert fitted.report.r2 > 0.98
    assert fitted.voltage(fitted.angle(2.2)) == pytest.approx(2.2)
    cubic = HandleVoltageMap.thesis_example("top")
    assert cubic.voltage(0.004) == pytest.approx(-0.002618 * 64 + 0.006711 * 16 + 0.007023 * 4 + 3.685)
    d = np.linspace(0.0, 0.015, 31)
    refit = HandleVoltageMap.fit(d, cubic.voltage(d))
    assert refit.coeffs == pytest.approx(cubic.coeffs, abs=1e-9)
    # the published cubic is monotonic only beyond ~4 mm (as the thesis notes)
    with pytest.raises(ValueError, match="monotonic"):
        cubic.handle(3.6)
    mono = HandleVoltageMap(cubic.coeffs, handle_range=(0.004, 0.015))
    assert mono.handle(mono.voltage(0.009)) == pytest.approx(0.009, abs=1e-12)


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="handle"):
        HandleAngleMap.fit([0.0, 0.001], [0.1, 0.2])
    with pytest.raises(ValueError, match="angle"):
        HandleAngleMap.fit(np.linspace(0, 0.01, 5), [0, 1, 2, float("nan"), 4])
    with pytest.raises(ValueError, match="handle_range"):
        HandleAngleMap(a=1.0, b=1.0, c=0.0, handle_range=(0.02, 0.01))
    with pytest.raises(ValueError, match="slope"):
        VoltageAngleMap(slope=0.0, offset=1.0)
    assert FitReport.of([1, 2, 3], [1, 2, 3]).r2 == 1.0


def test_dict_round_trip():
    m = HandleAngleMap.fit(np.linspace(0, 0.02, 10), HandleAngleMap.thesis_example().angle(np.linspace(0, 0.02, 10)))
    assert HandleAngleMap.from_dict(m.to_dict()) == m
    with pytest.raises(ValueError, match="handle_map: unknown extra"):
        HandleAngleMap.from_dict({**m.to_dict(), "extra": 1})
