"""Marker tracking on rendered frames with analytic ground truth: accuracy, loss, bad input."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from slave.vision import LossReason, track_markers, track_markers_detailed
from test_vision_synth import BASE_PX, MARKER_S_MM, MM_PER_PX, curvature_profile, render, shape, to_px

SPACING_MM = MARKER_S_MM[1] - MARKER_S_MM[0]


def _truth_px(t):
    return [np.array(to_px(*t.markers_mm[n])) for n in ("proximal", "distal")]


def test_centroids_and_angle_within_targets_on_noisy_frames():
    rng = np.random.default_rng(7)
    errs_px, errs_deg = [], []
    for kappa0 in np.linspace(0.0, 0.058, 12):                 # tip angle 0° .. ~158°
        t = shape(curvature_profile(kappa0))
        img = render(t, rng=rng, noise=4.0, blur=0.8)
        r = track_markers_detailed(img, MM_PER_PX, BASE_PX)
        assert r.ok, r.reason
        for got, want in zip((r.proximal_px, r.distal_px), _truth_px(t)):
            errs_px.append(math.hypot(got[0] - want[0], got[1] - want[1]))
        errs_deg.append((r.angle_deg - t.tip_angle_deg + 180) % 360 - 180)
        d = track_markers(img, MM_PER_PX, BASE_PX)
        np.testing.assert_allclose(d["distal_mm"], t.markers_mm["distal"], atol=0.3 * MM_PER_PX * 3)
    assert np.sqrt(np.mean(np.square(errs_px))) < 0.3
    assert np.sqrt(np.mean(np.square(errs_deg))) < 0.5


def test_result_is_in_base_frame_mm_with_image_up_as_plus_y():
    t = shape(curvature_profile(0.03))               # bends toward +y, i.e. up in the image
    d = track_markers(render(t), MM_PER_PX, BASE_PX)
    assert d["proximal_mm"][1] > 0 and d["distal_mm"][1] > d["proximal_mm"][1]
    np.testing.assert_allclose(d["proximal_mm"], t.markers_mm["proximal"], atol=0.05)
    assert d["angle_deg"] == pytest.approx(t.tip_angle_deg, abs=0.5)


def test_second_red_object_off_the_catheter_is_ignored():
    t = shape(curvature_profile(0.02))
    img = render(t, distractor_px=(600.0, 450.0, 10.0))
    r = track_markers_detailed(img, MM_PER_PX, BASE_PX)
    assert r.ok and len(r.candidates) == 2   # far from the dark catheter: not even measured
    assert r.angle_deg == pytest.approx(t.tip_angle_deg, abs=0.5)


def test_occluded_marker_plus_distractor_gives_no_pose_rather_than_a_wrong_one():
    t = shape(curvature_profile(0.02))
    pu, pv = _truth_px(t)[0]
    img = render(t, distractor_px=(600.0, 450.0, 10.0), occlude_px=(pu, pv, 16.0))
    r = track_markers_detailed(img, MM_PER_PX, BASE_PX)
    assert r.reason is LossReason.ONE_MARKER
    assert track_markers(img, MM_PER_PX, BASE_PX) is None


def test_red_object_on_the_catheter_is_ambiguous_unless_the_spacing_is_known():
    t = shape(curvature_profile(0.02))
    mu, mv = to_px(*t.at(40.0))                        # a red blob on the flexing section
    img = render(t, distractor_px=(float(mu), float(mv), 10.0))
    assert track_markers_detailed(img, MM_PER_PX, BASE_PX).reason is LossReason.AMBIGUOUS
    r = track_markers_detailed(img, MM_PER_PX, BASE_PX, spacing_mm=SPACING_MM)
    assert r.ok and r.angle_deg == pytest.approx(t.tip_angle_deg, abs=0.5)


def test_partial_occlusion_still_tracks():
    t = shape(curvature_profile(0.03))
    du, dv = _truth_px(t)[1]
    img = render(t, occlude_px=(du + 12.0, dv, 8.0))   # covers a slice of the distal disc
    r = track_markers_detailed(img, MM_PER_PX, BASE_PX)
    assert r.ok
    assert r.angle_deg == pytest.approx(t.tip_angle_deg, abs=3.0)


@pytest.mark.parametrize("case", ["lost_both", "lost_one", "swapped_channels", "blank", "noise", "black"])
def test_lost_or_wrong_content_gives_none_with_a_reason(case):
    t = shape(curvature_profile(0.025))
    rng = np.random.default_rng(3)
    if case == "lost_both":
        img, want = render(t, markers=False), {LossReason.NO_MARKERS}
    elif case == "lost_one":
        u, v = _truth_px(t)[1]
        img, want = render(t, occlude_px=(u, v, 16.0)), {LossReason.ONE_MARKER}
    elif case == "swapped_channels":                   # RGB given for BGR: markers turn blue
        img, want = cv2.cvtColor(render(t), cv2.COLOR_BGR2RGB), {LossReason.NO_MARKERS}
    elif case == "blank":
        img, want = np.full((480, 640, 3), 200, np.uint8), {LossReason.NO_MARKERS}
    elif case == "black":
        img, want = np.zeros((480, 640, 3), np.uint8), {LossReason.NO_MARKERS}
    else:                                              # corrupt frame: colour noise everywhere
        img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
        want = {LossReason.NO_MARKERS, LossReason.OFF_CATHETER, LossReason.AMBIGUOUS, LossReason.ONE_MARKER}
    r = track_markers_detailed(img, MM_PER_PX, BASE_PX)
    assert r.reason in want
    assert track_markers(img, MM_PER_PX, BASE_PX) is None


@pytest.mark.parametrize("image, word", [
    (np.zeros((480, 640, 3), np.float32), "dtype"),
    (np.zeros((480, 640), np.uint8), "shape"),
    (np.zeros((480, 640, 4), np.uint8), "shape"),
    (np.zeros((0, 640, 3), np.uint8), "empty"),
    ([[1, 2, 3]], "numpy array"),
    (None, "numpy array"),
])
def test_bad_images_raise_clear_value_error(image, word):
    with pytest.raises(ValueError, match=f"image_bgr.*{word}"):
        track_markers(image, MM_PER_PX, BASE_PX)


@pytest.mark.parametrize("mm_per_px, base_px, name", [
    (0.0, BASE_PX, "mm_per_px"), (float("nan"), BASE_PX, "mm_per_px"), ("x", BASE_PX, "mm_per_px"),
    (MM_PER_PX, (1.0,), "base_px"), (MM_PER_PX, (float("inf"), 2.0), "base_px"), (MM_PER_PX, None, "base_px"),
])
def test_bad_calibration_raises_value_error_naming_it(mm_per_px, base_px, name):
    img = render(shape(curvature_profile(0.02)))
    with pytest.raises(ValueError, match=name):
        track_markers(img, mm_per_px, base_px)


def test_non_contiguous_view_is_accepted():
    t = shape(curvature_profile(0.02))
    big = np.zeros((480, 640 * 2, 3), np.uint8)
    big[:, ::2] = render(t)
    d = track_markers(big[:, ::2], MM_PER_PX, BASE_PX)
    assert d is not None and d["angle_deg"] == pytest.approx(t.tip_angle_deg, abs=0.5)
