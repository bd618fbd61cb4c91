"""Vision on the simulator's camera frames (``sim.render.render_frame``: optical blur, read and
shot noise, vignetting, tissue slab), against the renderer's ground truth and the analytic
shapes fed to it; and on frames of the simulated bench (``sim.world.World.render``)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slave.vision import extract_centerline_detailed, track_markers_detailed
from test_vision_synth import DIAMETER_MM, RIGID_MM, curvature_profile, shape

render = pytest.importorskip("sim.render")
camera = pytest.importorskip("sim.camera")

CAM = camera.CameraConfig()
CAL = CAM.calibration()
KAPPAS = (0.006, 0.015, 0.025, 0.035, 0.045, 0.052)        # tip angle ~16° .. ~142°


def _frame(kappa0, rng, tissue=None):
    t = shape(curvature_profile(kappa0))
    centerline = np.stack([t.x_mm, t.y_mm], -1)[::20] * 1e-3
    markers = {n: tuple(np.asarray(v) * 1e-3) for n, v in t.markers_mm.items()}
    img, ft = render.render_frame(centerline, RIGID_MM * 1e-3, DIAMETER_MM * 1e-3, markers, tissue, CAM, rng)
    return t, img, ft


def _distance_to(truth_px: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    seg = np.hypot(*np.diff(truth_px, axis=0).T)
    arc = np.concatenate(([0.0], np.cumsum(seg)))
    fine = np.linspace(0.0, arc[-1], 8000)
    tu, tv = np.interp(fine, arc, truth_px[:, 0]), np.interp(fine, arc, truth_px[:, 1])
    return np.array([np.min(np.hypot(tu - a, tv - b)) for a, b in zip(u, v)])


def test_markers_within_targets_on_simulator_frames():
    rng = np.random.default_rng(21)
    errs_px, errs_deg = [], []
    for _ in range(3):
        for kappa0 in KAPPAS:
            _, img, ft = _frame(kappa0, rng)
            r = track_markers_detailed(img, CAL["mm_per_px"], CAL["base_px"])
            assert r.ok, r.reason
            for got, name in ((r.proximal_px, "proximal"), (r.distal_px, "distal")):
                want = ft.markers_px[name]
                errs_px.append(math.hypot(got[0] - want[0], got[1] - want[1]))
            errs_deg.append(r.angle_deg - math.degrees(ft.marker_angle))
    assert np.sqrt(np.mean(np.square(errs_px))) < 0.3
    assert np.sqrt(np.mean(np.square(errs_deg))) < 0.5


@pytest.mark.parametrize("method", ["algorithm1", "trace"])
def test_centerline_curvature_and_length_within_targets_on_simulator_frames(method):
    rng = np.random.default_rng(22)
    sq, kerr, lerr = [], [], []
    for kappa0 in KAPPAS:
        t, img, ft = _frame(kappa0, rng)
        c = extract_centerline_detailed(img, CAL["mm_per_px"], CAL["base_px"], method=method)
        u = CAL["base_px"][0] + c.x_mm / CAL["mm_per_px"]
        v = CAL["base_px"][1] - c.y_mm / CAL["mm_per_px"]
        sq.append(_distance_to(ft.centerline_px, u, v) ** 2)
        mid = (c.s_mm > 24.0) & (c.s_mm < 46.0)                 # constant-curvature section: 20-50 mm
        kerr.append(abs(np.mean(c.curvature_per_mm[mid]) - kappa0) / kappa0)
        kerr.append(np.sqrt(np.mean((c.curvature_per_mm[mid] - kappa0) ** 2)) / kappa0)
        lerr.append(abs(c.length_mm - t.s_mm[-1]) / t.s_mm[-1])
    assert np.sqrt(np.mean(np.concatenate(sq))) < 0.5
    assert max(kerr) < 0.10, kerr
    assert max(lerr) < 0.02, lerr


def test_tissue_in_view_does_not_disturb_markers_or_shape():
    rng = np.random.default_rng(23)
    t = shape(curvature_profile(0.03))
    tip = np.array([t.x_mm[-1], t.y_mm[-1]]) * 1e-3
    tissue = (tip + np.array([0.0, 0.5e-3]), np.array([0.0, -1.0]))     # wall just above the tip, facing down
    _, img, ft = _frame(0.03, rng, tissue=tissue)
    r = track_markers_detailed(img, CAL["mm_per_px"], CAL["base_px"])
    assert r.ok and r.angle_deg == pytest.approx(math.degrees(ft.marker_angle), abs=0.5)
    c = extract_centerline_detailed(img, CAL["mm_per_px"], CAL["base_px"])
    u = CAL["base_px"][0] + c.x_mm / CAL["mm_per_px"]
    v = CAL["base_px"][1] - c.y_mm / CAL["mm_per_px"]
    assert np.sqrt(np.mean(_distance_to(ft.centerline_px, u, v) ** 2)) < 0.5
