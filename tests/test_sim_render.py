"""Rendered camera frames put the catheter, markers and base where the ground truth says.

Everything is measured on the image with OpenCV, independently of the renderer: colour
thresholds + image moments for the red markers and the green base disc, the centre of the
dark intensity profile across the tube for the centerline. Shapes are analytic (arcs and a
curvature profile integrated here), and expected pixels come from the camera convention of docs/architecture.md
written out in this file (u = u0 + x / s, v = v0 - y / s), not from sim.camera.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sim.camera import CameraConfig, FrameDelay
from sim.render import DEFAULT_STYLE, render_frame

FLEX = 0.065        # flexing section, m
TIP = 0.015         # rigid ablation tip, m
DIAMETER = 7 / 3 * 1e-3   # 7 Fr
CAM = CameraConfig()


def expected_px(points_m, cam=CAM):
    p = np.asarray(points_m, dtype=float)
    s = cam.mm_per_px * 1e-3
    return np.stack([cam.base_px[0] + p[..., 0] / s, cam.base_px[1] - p[..., 1] / s], axis=-1)


def catheter(curvature, n_flex=65, n_tip=15):
    """Centerline of a flexing section with curvature(s) (1/m) followed by a straight rigid tip,
    integrated with the midpoint rule on a fine grid; markers 4 and 11 mm along the rigid tip."""
    s = np.linspace(0.0, FLEX, 20 * n_flex + 1)
    k = curvature(s)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * np.diff(s))])
    mid = 0.5 * (theta[1:] + theta[:-1])
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(np.diff(s)[:, None] * np.c_[np.cos(mid), np.sin(mid)], axis=0)])
    flex = xy[::20]
    phi = theta[-1]
    d = np.array([math.cos(phi), math.sin(phi)])
    tip = flex[-1] + np.linspace(0.0, TIP, n_tip + 1)[1:, None] * d
    markers = {"proximal": flex[-1] + 0.004 * d, "distal": flex[-1] + 0.011 * d}
    return np.vstack([flex, tip]), markers, phi


def arc(angle_deg):
    return catheter(lambda s: np.full_like(s, math.radians(angle_deg) / FLEX))


def s_curve():  # contact-like: bent one way at the base, the other way near the tip
    return catheter(lambda s: 40.0 * np.cos(math.pi * s / FLEX) + 8.0)


SHAPES = {"straight": arc(0.0), "arc45": arc(45.0), "arc100": arc(100.0), "arc150": arc(150.0), "s_curve": s_curve()}


def redness(img):
    b, g, r = cv2.split(img.astype(np.int16))
    return r - np.maximum(g, b)


def greenness(img):
    b, g, r = cv2.split(img.astype(np.int16))
    return g - np.maximum(r, b)


def blobs(mask):
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return [(stats[i, cv2.CC_STAT_AREA], centroids[i]) for i in range(1, n)]


def cross_profile(gray, centre, normal, half):
    """Bilinear intensity samples along ``normal`` through ``centre``, offsets -half..half (0.1 px)."""
    off = np.arange(-half, half + 1e-9, 0.1)
    pts = centre[None, :] + off[:, None] * normal[None, :]
    mx = pts[:, 0].astype(np.float32).reshape(1, -1)
    my = pts[:, 1].astype(np.float32).reshape(1, -1)
    return off, cv2.remap(gray, mx, my, cv2.INTER_LINEAR).ravel().astype(float)


def tube_centre_and_width(gray, centre, normal, radius_px):
    """Centre (offset along ``normal``, px) and width of the dark tube profile: the centroid of
    the darkening above half depth, and the darkening's integral over its plateau depth (the
    width of a sharp-edged tube with the same area, blind to blur and edge anti-aliasing)."""
    off, prof = cross_profile(gray, centre, normal, radius_px + 6.0)
    bg = 0.5 * (prof[:20].mean() + prof[-20:].mean())
    depth = np.clip(bg - prof, 0.0, None)
    plateau = np.median(depth[np.abs(off) < 0.5 * radius_px])
    w = depth * (depth >= 0.5 * plateau)
    centre_off = float((off * w).sum() / w.sum())
    return centre_off, float(depth.sum() * 0.1 / plateau)


@pytest.mark.parametrize("name", list(SHAPES))
def test_markers_base_and_centerline_are_where_the_truth_says(name):
    centerline, markers, phi = SHAPES[name]
    img, truth = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, np.random.default_rng(7))
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8

    # the truth follows the camera convention of docs/architecture.md
    np.testing.assert_allclose(truth.centerline_px, expected_px(centerline), atol=1e-9)
    for k in ("proximal", "distal"):
        np.testing.assert_allclose(truth.markers_px[k], expected_px(markers[k]), atol=1e-9)
    assert truth.base_px == CAM.base_px
    assert truth.tip[2] == pytest.approx(phi, abs=1e-9)
    assert truth.markers_visible

    # red markers: threshold + moments
    found = [b for b in blobs(redness(img) > 100) if b[0] > 20]
    assert len(found) == 2
    r_px = 0.5 * DIAMETER / (CAM.mm_per_px * 1e-3)
    for key in ("proximal", "distal"):
        want = expected_px(markers[key])
        area, c = min(found, key=lambda b: np.hypot(*(b[1] - want)))
        assert np.hypot(*(c - want)) < 0.25, (key, c, want)
        assert area == pytest.approx(math.pi * r_px**2, rel=0.2)

    # green base disc
    found = [b for b in blobs(greenness(img) > 60) if b[0] > 20]
    assert len(found) == 1
    assert np.hypot(*(found[0][1] - np.array(CAM.base_px))) < 0.25

    # dark tube: centre of the cross profile, away from the discs and the rounded end
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
    px = expected_px(centerline)
    arc_len = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(centerline, axis=0).T))])
    marker_px = [expected_px(markers[k]) for k in ("proximal", "distal")]
    errors, widths = [], []
    for i in range(1, len(px) - 1):
        if arc_len[i] < 0.004 or arc_len[-1] - arc_len[i] < 0.003:
            continue
        if min(np.hypot(*(px[i] - m)) for m in marker_px) < 2.0 * r_px:
            continue
        t = px[i + 1] - px[i - 1]
        t /= np.hypot(*t)
        n = np.array([-t[1], t[0]])
        off, width = tube_centre_and_width(gray, px[i], n, r_px)
        errors.append(off)
        widths.append(width)
    errors = np.abs(errors)
    assert len(errors) > 40
    assert errors.max() < 0.3, errors.max()
    # the tube is 7 Fr wide
    assert np.median(widths) == pytest.approx(2 * r_px, abs=0.3)


@pytest.mark.parametrize("angle_deg", [a for a in range(0, 360, 15) if not 150 <= a <= 210])
def test_tube_centre_and_width_hold_at_every_slope(angle_deg):
    """Straight tubes at all slopes (anti-aliasing that depends on slope would show here)."""
    cam = CameraConfig(base_px=(320.0, 240.0))
    d = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    centerline = np.linspace(0.0, 0.04, 41)[:, None] * d
    markers = {"proximal": 0.030 * d, "distal": 0.036 * d}
    img, _ = render_frame(centerline, 0.012, DIAMETER, markers, None, cam, np.random.default_rng(angle_deg))
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
    px = expected_px(centerline, cam)
    r_px = 0.5 * DIAMETER / (cam.mm_per_px * 1e-3)
    n = np.array([-d[1], -d[0]])          # image-axis normal (v points down)
    found = [tube_centre_and_width(gray, px[i], n, r_px) for i in range(6, 26)]
    offsets, widths = np.array(found).T
    assert np.abs(offsets).max() < 0.15
    assert np.median(widths) == pytest.approx(2 * r_px, abs=0.2)
    marks = [b for b in blobs(redness(img) > 100) if b[0] > 20]
    for key in ("proximal", "distal"):
        want = expected_px(markers[key], cam)
        assert min(np.hypot(*(c - want)) for _, c in marks) < 0.2


def test_body_drawn_back_into_the_sheath_is_hidden_by_it():
    centerline, markers, _ = arc(70.0)
    slip = np.array([-0.005, 0.0])                   # the whole catheter 5 mm back into the sheath
    img, truth = render_frame(centerline + slip, TIP, DIAMETER, {k: v + slip for k, v in markers.items()}, None,
                              CAM, None)
    u, v = expected_px(np.array([-0.0035, 0.0])).round().astype(int)   # on the axis, inside the sheath
    assert np.abs(img[v, u].astype(int) - DEFAULT_STYLE.sheath_bgr).max() <= 3
    u, v = expected_px(centerline[20] + slip).round().astype(int)      # outside: the dark tube
    assert np.abs(img[v, u].astype(int) - DEFAULT_STYLE.catheter_bgr).max() <= 3
    np.testing.assert_allclose(truth.centerline_px[0], expected_px(slip), atol=1e-9)


def test_tissue_is_drawn_behind_its_surface_line():
    centerline, markers, _ = arc(60.0)
    point, normal = np.array([0.075, 0.02]), np.array([-1.0, 0.25])
    normal = normal / np.hypot(*normal)
    img, truth = render_frame(centerline, TIP, DIAMETER, markers, (point, normal), CAM, None)
    s = CAM.mm_per_px * 1e-3
    inside = expected_px(point - 0.003 * normal).round().astype(int)
    outside = expected_px(point + 0.003 * normal).round().astype(int)
    assert np.abs(img[inside[1], inside[0]].astype(int) - DEFAULT_STYLE.tissue_bgr).max() <= 8
    assert np.abs(img[outside[1], outside[0]].astype(int) - DEFAULT_STYLE.background_bgr).max() <= 25
    # the 50 % crossing of the tissue edge lies on the surface line
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
    n_img = np.array([normal[0], -normal[1]])
    off, prof = cross_profile(gray, expected_px(point), n_img, 8.0)
    lo, hi = prof[:20].mean(), prof[-20:].mean()
    k = np.flatnonzero(np.diff(np.sign(prof - 0.5 * (lo + hi))))[0]
    edge = off[k] + (0.5 * (lo + hi) - prof[k]) / (prof[k + 1] - prof[k]) * 0.1
    assert abs(edge) < 0.3
    assert truth.tissue_px is not None
    np.testing.assert_allclose(truth.tissue_px[0], expected_px(point), atol=1e-9)
    assert s > 0


def test_markers_stay_accurate_on_tissue_in_contact():
    centerline, markers, _ = s_curve()
    tip = centerline[-1]
    d = centerline[-1] - centerline[-2]
    normal = -d / np.hypot(*d)                       # wall facing the tip, touching its apex
    img, _ = render_frame(centerline, TIP, DIAMETER, markers, (tip, normal), CAM, np.random.default_rng(3))
    found = [b for b in blobs(redness(img) > 100) if b[0] > 20]
    assert len(found) == 2
    for key in ("proximal", "distal"):
        want = expected_px(markers[key])
        c = min(found, key=lambda b: np.hypot(*(b[1] - want)))[1]
        assert np.hypot(*(c - want)) < 0.3


def test_sensor_noise_follows_read_and_shot_noise():
    centerline, markers, _ = arc(30.0)
    clean, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, None)
    noisy, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, np.random.default_rng(11))
    diff = noisy.astype(float) - clean.astype(float)
    patch = (slice(20, 80), slice(520, 620))          # background only
    level = clean[patch].mean()
    want = math.sqrt(CAM.read_noise_dn**2 + level / CAM.electrons_per_dn)
    assert diff[patch].std() == pytest.approx(want, rel=0.15)
    assert abs(diff[patch].mean()) < 0.3


def test_frames_are_reproducible_and_noise_changes_between_frames():
    centerline, markers, _ = arc(80.0)
    a, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, np.random.default_rng(5))
    b, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, np.random.default_rng(5))
    assert np.array_equal(a, b)
    rng = np.random.default_rng(5)
    c, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, rng)
    d, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, rng)
    assert np.mean(c != d) > 0.5
    e, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, None)
    f, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CAM, None)
    assert np.array_equal(e, f)


def test_blur_softens_edges_without_moving_markers():
    centerline, markers, _ = arc(70.0)
    sharp, truth = render_frame(centerline, TIP, DIAMETER, markers, None, CameraConfig(blur_sigma_px=0.0), None)
    soft, _ = render_frame(centerline, TIP, DIAMETER, markers, None, CameraConfig(blur_sigma_px=1.5), None)
    assert np.abs(cv2.Laplacian(soft, cv2.CV_32F)).mean() < 0.7 * np.abs(cv2.Laplacian(sharp, cv2.CV_32F)).mean()
    for img in (sharp, soft):
        found = [b for b in blobs(redness(img) > 100) if b[0] > 20]
        want = np.array(truth.markers_px["distal"])
        c = min(found, key=lambda b: np.hypot(*(b[1] - want)))[1]
        assert np.hypot(*(c - want)) < 0.25


def test_other_scales_and_base_pixels_follow_the_convention():
    cam = CameraConfig(mm_per_px=0.15, base_px=(60.5, 430.25))
    centerline, markers, _ = arc(90.0)
    img, truth = render_frame(centerline, TIP, DIAMETER, markers, None, cam, np.random.default_rng(2))
    found = [b for b in blobs(redness(img) > 100) if b[0] > 20]
    for key in ("proximal", "distal"):
        want = expected_px(markers[key], cam)
        np.testing.assert_allclose(truth.markers_px[key], want, atol=1e-9)
        c = min(found, key=lambda b: np.hypot(*(b[1] - want)))[1]
        assert np.hypot(*(c - want)) < 0.25
    g = [b for b in blobs(greenness(img) > 60) if b[0] > 20]
    assert np.hypot(*(g[0][1] - np.array([60.5, 430.25]))) < 0.25


def test_markers_outside_the_image_are_reported_not_visible():
    centerline, markers, _ = arc(20.0)
    cam = CameraConfig(base_px=(300.0, 240.0))      # the tip runs off the right edge
    _, truth = render_frame(centerline, TIP, DIAMETER, markers, None, cam, None)
    assert not truth.markers_visible


def test_truth_serialises_to_json_ready_dict():
    import json

    centerline, markers, _ = arc(45.0)
    _, truth = render_frame(centerline, TIP, DIAMETER, markers, (np.array([0.08, 0.0]), np.array([-1.0, 0.0])),
                            CAM, None, stamp=1.5)
    d = json.loads(json.dumps(truth.to_dict()))
    assert d["stamp"] == 1.5 and len(d["centerline_px"]) == len(centerline)
    assert d["tip_angle_deg"] == pytest.approx(45.0)
    assert d["marker_angle_deg"] == pytest.approx(45.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"centerline": np.zeros((1, 2))}, "centerline"),
    ({"centerline": np.array([[0, 0], [np.nan, 1.0]])}, "centerline"),
    ({"tip_length": 0.2}, "tip_length"),
    ({"diameter": -1.0}, "diameter"),
    ({"markers": {"proximal": (0, 0)}}, "markers"),
    ({"markers": {"proximal": (0, 0), "distal": (0, np.inf)}}, "markers"),
    ({"tissue": ((0, 0), (0, 0))}, "normal"),
])
def test_bad_input_is_a_value_error_naming_the_parameter(kwargs, match):
    centerline, markers, _ = arc(30.0)
    args = {"centerline": centerline, "tip_length": TIP, "diameter": DIAMETER, "markers": markers,
            "tissue": None, "camera": CAM}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        render_frame(**args)


@pytest.mark.parametrize("kwargs", [{"marker_bgr": (0, 0, 300)}, {"tissue_thickness": 0.0}, {"base_diameter": -1.0},
                                    {"marker_diameter": float("nan")}])
def test_render_style_rejects_bad_values(kwargs):
    from sim.render import RenderStyle

    with pytest.raises(ValueError, match=next(iter(kwargs))):
        RenderStyle(**kwargs)


def test_a_catheter_outside_the_image_renders_an_empty_scene():
    centerline, markers, _ = arc(40.0)
    far = np.array([1.0, 1.0])
    img, truth = render_frame(centerline + far, TIP, DIAMETER, {k: v + far for k, v in markers.items()}, None,
                              CAM, None)
    assert not truth.markers_visible
    assert not np.any(redness(img) > 100)


# -- camera --------------------------------------------------------------------------------

def test_camera_mapping_round_trips_and_matches_design_convention():
    pts = np.array([[0.0, 0.0], [0.01, 0.02], [-0.003, 0.05]])
    px = CAM.to_px(pts)
    np.testing.assert_allclose(px, expected_px(pts))
    np.testing.assert_allclose(CAM.to_metres(px), pts, atol=1e-15)
    assert CAM.calibration() == {"mm_per_px": 0.2, "base_px": (110.0, 400.0)}


@pytest.mark.parametrize("kwargs", [{"fps": 0}, {"mm_per_px": -0.1}, {"width": 10}, {"base_px": (1.0, np.nan)},
                                    {"latency_frames": (2, 1)}, {"read_noise_dn": -1}, {"vignetting": 1.0}])
def test_camera_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        CameraConfig(**kwargs)


def test_camera_config_from_mapping_rejects_unknown_keys_and_round_trips():
    cam = CameraConfig.from_mapping({"fps": 25.0, "base_px": [100, 300]})
    assert cam.fps == 25.0 and cam.base_px == (100.0, 300.0)
    assert CameraConfig.from_mapping(cam.to_dict()) == cam
    with pytest.raises(ValueError, match="frame_rate"):
        CameraConfig.from_mapping({"frame_rate": 30})


def test_exposures_fall_on_the_frame_clock():
    t = CAM.exposures_between(0.0, 1.0)
    assert len(t) == 30 and t[0] == pytest.approx(1 / 30) and t[-1] == pytest.approx(1.0)
    assert len(CAM.exposures_between(1.0, 1.0)) == 0


def test_frame_delay_delivers_one_to_two_frames_late_in_order():
    delay: FrameDelay[int] = FrameDelay(CAM, np.random.default_rng(0))
    period = CAM.frame_period
    assert delay.latest(0.0) is None
    lags, seen = [], []
    for k in range(300):
        t = k * period
        delay.push(t, k)
        now = t + 0.5 * period            # the loop looks between exposures
        got = delay.latest(now)
        if got is not None:
            stamp, item = got
            assert stamp == pytest.approx(item * period)
            lags.append(now - stamp)
            seen.append(item)
    assert all(b >= a for a, b in zip(seen, seen[1:]))           # never goes back in time
    lags = np.array(lags) / period
    assert lags.min() >= 1.0 - 1e-9 and lags.max() <= 2.5 + 1e-9   # 1-2 frames (+ the half-frame look)
    assert {1, 2} <= set(np.round(lags - 0.5).astype(int))        # both latencies occur
    assert delay.pending() <= 2


# -- catheter-sim render -------------------------------------------------------------------

def _measured_markers(img):
    found = sorted((b for b in blobs(redness(img) > 100) if b[0] > 20), key=lambda b: -b[0])[:2]
    return [c for _, c in found]


def test_render_command_presses_with_the_requested_force_and_writes_truth(tmp_path, capsys):
    import json

    from sim.cli import main

    out, truth = tmp_path / "frame.png", tmp_path / "truth.json"
    rc = main(["render", "--handle-mm", "21", "--force-gf", "10", "--out", str(out), "--truth", str(truth), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    record = json.loads(truth.read_text())
    assert summary["force_gf"] == pytest.approx(10.0, abs=0.05) and record["in_contact"]
    assert record["handle_mm"] == pytest.approx(21.0)
    img = cv2.imread(str(out))
    assert img.shape == (480, 640, 3)
    # the PNG shows the markers where the truth file says, and the truth follows the camera mapping of docs/architecture.md
    for key in ("proximal", "distal"):
        want = np.array(record["markers_px"][key])
        np.testing.assert_allclose(want, expected_px(np.array(record["markers_m"][key])), atol=1e-9)
        got = min(_measured_markers(img), key=lambda c: np.hypot(*(c - want)))
        assert np.hypot(*(got - want)) < 0.3
    assert record["calibration"] == {"mm_per_px": CAM.mm_per_px, "base_px": list(CAM.base_px)}
    # the tip touches the tissue surface drawn in the frame (penetration = force / stiffness)
    (pu, pv), (nu, nv) = record["tissue_px"]
    tip = np.array(record["tip_px"])
    depth_px = -((tip[0] - pu) * nu + (tip[1] - pv) * nv)
    assert depth_px * CAM.mm_per_px * 1e-3 * 100.0 == pytest.approx(10.0 * 9.80665e-3, rel=0.1)


def test_render_command_free_space_frame(tmp_path, capsys):
    import json

    from sim.cli import main

    out = tmp_path / "free.png"
    assert main(["render", "--handle-mm", "15", "--out", str(out), "--json", "--clean"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["force_gf"] == 0.0 and not summary["in_contact"] and summary["markers_visible"]
    img = cv2.imread(str(out))
    for key in ("proximal", "distal"):
        want = np.array(summary["markers_px"][key])
        got = min(_measured_markers(img), key=lambda c: np.hypot(*(c - want)))
        assert np.hypot(*(got - want)) < 0.3


@pytest.mark.parametrize("argv, match", [
    (["--handle-mm", "30"], "handle-mm"),
    (["--handle-mm", "10", "--force-gf", "-1"], "force-gf"),
    (["--handle-mm", "10", "--out-ext", "jpg"], "png"),
    (["--handle-mm", "nan"], "handle-mm"),
])
def test_render_command_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, match):
    from sim.cli import main

    if "--out-ext" in argv:
        argv = argv[:2] + ["--out", str(tmp_path / "frame.jpg")]
    else:
        argv = argv + ["--out", str(tmp_path / "frame.png")]
    assert main(["render", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err
