"""Centerline extraction (Algorithm 1 and tube tracing) against analytic shapes."""
from __future__ import annotations

import numpy as np
import pytest

from slave.vision import CenterlineNotFound, extract_centerline, extract_centerline_detailed
from test_vision_synth import (BASE_PX, FLEX_MM, MM_PER_PX, RIGID_MM, Truth, curvature_profile, render, shape,
                               to_px)

METHODS = ["algorithm1", "trace"]
MID = (24.0, 46.0)              # well inside the constant-curvature section (20-50 mm) of the test shapes


def _distance_px(c, t: Truth) -> np.ndarray:
    """Distance of each extracted sample to the true centerline, px."""
    tu, tv = to_px(t.x_mm, t.y_mm)
    u, v = to_px(c.x_mm, c.y_mm)
    return np.array([np.min(np.hypot(tu - a, tv - b)) for a, b in zip(u, v)])


@pytest.mark.parametrize("method", METHODS)
def test_shape_curvature_and_length_within_targets(method):
    rng = np.random.default_rng(11)
    rms, kerr, lerr = [], [], []
    for kappa0 in (0.008, 0.02, 0.032, 0.045):                    # tip angle ~22° .. ~122°
        t = shape(curvature_profile(kappa0))
        c = extract_centerline_detailed(render(t, rng=rng, noise=4.0, blur=0.8), MM_PER_PX, BASE_PX, method=method)
        rms.append(np.sqrt(np.mean(_distance_px(c, t) ** 2)))
        mid = (c.s_mm > MID[0]) & (c.s_mm < MID[1])
        kerr.append(np.max(np.abs(c.curvature_per_mm[mid].mean() - kappa0)) / kappa0)
        kerr.append(np.sqrt(np.mean((c.curvature_per_mm[mid] - kappa0) ** 2)) / kappa0)
        lerr.append(abs(c.length_mm - (FLEX_MM + RIGID_MM)) / (FLEX_MM + RIGID_MM))
    assert max(rms) < 0.5, rms
    assert max(kerr) < 0.10, kerr
    assert max(lerr) < 0.02, lerr


@pytest.mark.parametrize("method", METHODS)
def test_points_at_given_distance_from_base(method):
    t = shape(curvature_profile(0.03))
    c = extract_centerline_detailed(render(t), MM_PER_PX, BASE_PX, method=method)
    for s in (10.0, 35.0, 50.0, 70.0):
        np.testing.assert_allclose(c.point_at(s), t.at(s), atol=0.02 * s)         # eq 5.1: thesis' 2 %
    with pytest.raises(ValueError, match="distance_mm"):
        c.point_at(c.length_mm + 5.0)


def test_public_function_returns_lists_at_half_millimetre_spacing():
    t = shape(curvature_profile(0.02))
    d = extract_centerline(render(t), MM_PER_PX, BASE_PX)
    assert set(d) >= {"s_mm", "x_mm", "y_mm", "curvature_per_mm"}
    assert all(isinstance(d[k], list) for k in ("s_mm", "x_mm", "y_mm", "curvature_per_mm"))
    assert len({len(d[k]) for k in ("s_mm", "x_mm", "y_mm", "curvature_per_mm")}) == 1
    np.testing.assert_allclose(np.diff(d["s_mm"])[:-1], 0.5)
    assert d["s_mm"][0] == 0.0 and abs(d["x_mm"][0]) < 0.05 and abs(d["y_mm"][0]) < 0.05


def test_straight_catheter_has_zero_curvature():
    c = extract_centerline_detailed(render(shape(curvature_profile(0.0))), MM_PER_PX, BASE_PX)
    assert np.max(np.abs(c.curvature_per_mm[5:-5])) < 1e-3
    assert np.max(np.abs(c.y_mm)) < 0.05


def test_inflection_point_shows_as_sign_change():
    def s_shape(s):                     # +κ over the first half of the flexing section, -κ over the second
        s = np.asarray(s, dtype=float)
        return np.where(s < 30, 0.02, np.where(s < 60, -0.02, 0.0))
    t = shape(s_shape)
    for method in METHODS:
        c = extract_centerline_detailed(render(t), MM_PER_PX, BASE_PX, method=method)
        assert np.mean(c.curvature_at(np.arange(8, 24))) == pytest.approx(0.02, rel=0.1)
        assert np.mean(c.curvature_at(np.arange(36, 54))) == pytest.approx(-0.02, rel=0.1)
        assert np.sqrt(np.mean(_distance_px(c, t) ** 2)) < 0.5


def test_trace_follows_a_curl_past_180_degrees():
    t = shape(curvature_profile(0.075))                  # tip angle ~204°
    base = (250.0, 400.0)
    c = extract_centerline_detailed(render(t, base_px=base), MM_PER_PX, base, method="trace")
    assert np.degrees(c.angle_rad[-1]) == pytest.approx(t.tip_angle_deg, abs=3.0)
    tu, tv = to_px(t.x_mm, t.y_mm, base_px=base)
    u, v = to_px(c.x_mm, c.y_mm, base_px=base)
    err = np.array([np.min(np.hypot(tu - a, tv - b)) for a, b in zip(u, v)])
    assert np.sqrt(np.mean(err ** 2)) < 0.5
    assert abs(c.length_mm - 80.0) < 1.6


def test_base_point_comes_from_the_green_disc_not_the_calibration():
    t = shape(curvature_profile(0.02))
    off = (BASE_PX[0] + 4.0, BASE_PX[1] - 3.0)          # calibration a few pixels off
    c = extract_centerline_detailed(render(t), MM_PER_PX, off)
    assert c.base_found_px == pytest.approx(BASE_PX, abs=0.1)
    # coordinates stay in the calibrated frame: the true base shows at (-4, -3) px from it
    assert c.x_mm[0] == pytest.approx(-4.0 * MM_PER_PX, abs=0.02)
    assert c.y_mm[0] == pytest.approx(-3.0 * MM_PER_PX, abs=0.02)


def test_without_green_disc_the_calibrated_base_is_used():
    t = shape(curvature_profile(0.02))
    c = extract_centerline_detailed(render(t, base_disc=False), MM_PER_PX, BASE_PX)
    assert c.base_found_px == BASE_PX
    assert np.sqrt(np.mean(_distance_px(c, t) ** 2)) < 0.5


@pytest.mark.parametrize("img", [np.full((480, 640, 3), 200, np.uint8), np.zeros((480, 640, 3), np.uint8),
                                 np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)])
def test_frames_without_a_catheter_raise_centerline_not_found(img):
    with pytest.raises(CenterlineNotFound):
        extract_centerline(img, MM_PER_PX, BASE_PX)


@pytest.mark.parametrize("kwargs, word", [
    (dict(image_bgr=np.zeros((480, 640), np.uint8)), "image_bgr"),
    (dict(image_bgr=np.zeros((480, 640, 3), np.uint16)), "image_bgr"),
    (dict(mm_per_px=-1.0), "mm_per_px"),
    (dict(base_px=(900.0, 10.0)), "base_px"),
    (dict(method="magic"), "method"),
])
def test_bad_arguments_raise_value_error(kwargs, word):
    args = dict(image_bgr=render(shape(curvature_profile(0.02))), mm_per_px=MM_PER_PX, base_px=BASE_PX)
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        extract_centerline_detailed(**args)
