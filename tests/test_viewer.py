"""meshcat viewer: scene geometry, and a headless Chromium screenshot that shows the catheter."""
import math
import shutil
import subprocess
import tempfile

import cv2
import numpy as np
import pytest

from master.viewer import CatheterViewer, arc_points, tube_mesh


def test_arc_points_end_at_the_analytic_constant_curvature_tip():
    L, a = 0.065, 1.1
    p = arc_points(L, a, n=200)
    k = a / L
    assert p[-1] == pytest.approx([math.sin(a) / k, (1 - math.cos(a)) / k], abs=1e-12)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    assert seg == pytest.approx(L, rel=1e-3)
    assert arc_points(L, 0.0)[-1] == pytest.approx([L, 0.0])


def test_tube_mesh_surrounds_the_polyline_at_its_radius():
    pts = arc_points(0.065, 0.8, n=20)
    verts, faces = tube_mesh(pts, 0.001, sides=8)
    assert verts.shape == (20 * 8, 3) and faces.shape == (2 * 8 * 19, 3) and faces.max() < len(verts)
    for i in (0, 7, 19):
        ring = verts[i * 8:(i + 1) * 8]
        assert np.linalg.norm(ring - [*pts[i], 0.0], axis=1) == pytest.approx(np.full(8, 0.001), rel=1e-6)
    with pytest.raises(ValueError, match="points"):
        tube_mesh(np.zeros((1, 2)), 0.001)


def test_viewer_refuses_a_rate_below_20_hz():
    with pytest.raises(ValueError, match="rate_hz"):
        CatheterViewer(vis=object(), rate_hz=10.0)


class _Recorder:
    """Stands in for meshcat.Visualizer: records what the viewer sends."""

    def __init__(self, path="", log=None):
        self.path, self.log = path, log if log is not None else []

    def __getitem__(self, k):
        return _Recorder(f"{self.path}/{k}", self.log)

    def __getattr__(self, name):
        return lambda *a, **kw: self.log.append((self.path, name, a))


def test_updates_are_throttled_to_the_viewer_rate():
    v = CatheterViewer(vis=_Recorder(), rate_hz=25.0)
    shape = {"points": arc_points(0.065, 0.5).tolist(), "tip": [0.07, 0.01, 0.5]}
    drawn = sum(v.update(shape, {"tip": [0.07, 0.01, 0.5]}, now=k * 0.01) for k in range(100))  # 1 s at 100 Hz
    assert drawn == 25


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed")
def test_headless_chromium_screenshot_shows_the_catheter(tmp_path):
    viewer = CatheterViewer(rate_hz=25.0)
    pts = arc_points(0.065, 1.0)
    x, y = pts[-1]
    tip = [x + 0.015 * math.cos(1.0), y + 0.015 * math.sin(1.0), 1.0]
    viewer.update({"points": pts.tolist(), "tip_length": 0.015, "free_tip_angle": 1.2,
                   "tissue": {"point": [0.04, 0.06], "normal": [0.0, -1.0]}},
                  {"tip": tip, "force_measured": 0.3}, band="safe", force_throttle=True)
    shot = tmp_path / "view.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
           "--virtual-time-budget=8000", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tempfile.mkdtemp(dir=tmp_path)}", "--window-size=800,600", f"--screenshot={shot}",
           viewer.url()]
    try:
        subprocess.run(cmd, capture_output=True, timeout=120)
    finally:
        viewer.close()
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (600, 800)
    b, g, r = (img[..., i].astype(int) for i in range(3))
    catheter = (b > 90) & (b - r > 50) & (b - g > 50) & (r < 80)       # the dark blue body
    arrow = (g > 120) & (g - r > 60) & (g - b > 60)                    # the green (safe band) force arrow
    tissue = (r > 180) & (r - g > 50) & (r - b > 50)                   # the pink tissue
    assert catheter.sum() > 800, catheter.sum()
    assert arrow.sum() > 50 and tissue.sum() > 2000
    # the body is an arc: it spans a good part of the frame in both directions
    ys, xs = np.nonzero(catheter)
    assert xs.max() - xs.min() > 100 and ys.max() - ys.min() > 60
    # +x is to the right and +y up: the base (left end) lies below the tip end
    left = ys[xs < xs.min() + 10].mean()
    right = ys[xs > xs.max() - 10].mean()
    assert left > right
