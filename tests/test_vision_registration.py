"""Two-camera registration (eqs 2.1-2.3) on rendered chessboard views of known geometry.

Both cameras are orthographic (telecentric-like) with small misalignments; the board is a
planar chessboard tilted 45° so that the top and the side camera see its face, moved by the
stage in 2-mm steps, 10 per axis (31 poses, as in §2.2.1). Views are drawn by warping a
high-resolution board texture with the exact affine map of each camera, so corner positions
are known exactly and found by OpenCV."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from slave.vision.registration import (chessboard_corners, fit_transform, register_chessboard, register_points,
                                       stack_views, to_3d)

PATTERN = (4, 3)                 # inner corners: 12 per view (the thesis used 8; OpenCV needs ≥ 3 per side)
SQUARE_MM = 3.0
TEX_PX_PER_MM = 24.0
E1 = np.array([1.0, 0.0, 0.0])
E2 = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)     # the board rises toward +y and +z: both cameras see it
ORIGIN = np.array([-6.0, -6.0, -6.0])            # global position (mm) of the first inner corner at step 0


def _rot(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


class OrthoCamera:
    """Image (u, v) = scale · P · R · X + centre: P picks the two axes the camera sees."""

    def __init__(self, axes_rows: np.ndarray, scale: float, centre, misalign=(0.0, 0.0, 0.0)):
        self.M = scale * axes_rows @ _rot(*misalign)             # 2×3
        self.c = np.asarray(centre, dtype=float)

    def project(self, X: np.ndarray) -> np.ndarray:
        return np.atleast_2d(X) @ self.M.T + self.c


TOP = OrthoCamera(np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), 9.0, (330.0, 250.0), (0.01, -0.015, 0.02))
SIDE = OrthoCamera(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), 8.5, (310.0, 235.0), (0.02, 0.01, -0.012))


def _texture():
    """Board texture: (cols+1)×(rows+1) squares with a one-square white margin."""
    cols, rows = PATTERN
    sq = int(SQUARE_MM * TEX_PX_PER_MM)
    tex = np.full(((rows + 3) * sq, (cols + 3) * sq), 255, np.uint8)
    for i in range(rows + 1):
        for j in range(cols + 1):
            if (i + j) % 2 == 0:
                tex[(i + 1) * sq:(i + 2) * sq, (j + 1) * sq:(j + 2) * sq] = 0
    # texture pixel of board coordinate (a, b) mm, with (0, 0) at the first inner corner
    offset = 2 * sq - 0.5
    return cv2.GaussianBlur(tex, (0, 0), 3.5), offset      # band-limit before warping down


TEX, TEX_OFFSET = _texture()


def board_points(shift) -> np.ndarray:
    """Inner corners' global coordinates (row-major, OpenCV order) at a stage shift (mm)."""
    cols, rows = PATTERN
    pts = [ORIGIN + shift + SQUARE_MM * (j * E1 + i * E2) for i in range(rows) for j in range(cols)]
    return np.array(pts)


def render_view(cam: OrthoCamera, shift, noise=0.0, rng=None) -> np.ndarray:
    # image = cam(ORIGIN + shift + a E1 + b E2); texture px = TEX_OFFSET + TEX_PX_PER_MM * (a, b)
    o = cam.project(ORIGIN + shift)[0]
    A = np.column_stack([cam.M @ E1, cam.M @ E2]) / TEX_PX_PER_MM       # texture px -> image px
    b = o - A @ np.array([TEX_OFFSET, TEX_OFFSET])
    img = cv2.warpAffine(TEX, np.hstack([A, b[:, None]]), (640, 480), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=255)
    img = 30 + img.astype(np.float32) * (200 / 255)
    if noise > 0:
        img += (rng or np.random.default_rng(0)).normal(0.0, noise, img.shape).astype(np.float32)
    return cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def stage_steps():
    """Origin plus 10 steps of 2 mm along each axis: 31 poses."""
    steps = [np.zeros(3)]
    for axis in range(3):
        for k in range(1, 11):
            d = np.zeros(3)
            d[axis] = 2.0 * k
            steps.append(d)
    return steps


def _views(noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    steps = stage_steps()
    tops = [render_view(TOP, s, noise, rng) for s in steps]
    sides = [render_view(SIDE, s, noise, rng) for s in steps]
    return tops, sides, [board_points(s) for s in steps]


def test_opencv_finds_the_corners_where_the_camera_puts_them():
    img = render_view(TOP, np.zeros(3))
    found = chessboard_corners(img, PATTERN)
    want = TOP.project(board_points(np.zeros(3)))
    cols, rows = PATTERN
    g = found.reshape(rows, cols, 2)
    readings = [g, g[:, ::-1], g[::-1], g[::-1, ::-1]]            # OpenCV may read the grid from any corner
    assert min(np.linalg.norm(r.reshape(-1, 2) - want, axis=1).max() for r in readings) < 0.1


@pytest.mark.parametrize("form", ["thesis", "offset"])
def test_registration_without_noise_is_within_a_tenth_of_a_millimetre(form):
    tops, sides, boards = _views()
    reg = register_chessboard(tops, sides, boards, PATTERN, form=form)
    assert reg.n_points == 31 * 12
    assert max(reg.error_std_mm) <= 0.1 and max(reg.error_rms_mm) <= 0.1
    if form == "offset":                                  # well conditioned: every point within 0.1 mm
        assert reg.error_max_mm <= 0.1
    # points away from the board: project with the true cameras, back with T (eq 2.3)
    X = np.random.default_rng(5).uniform(-5.0, 15.0, (50, 3))
    err = np.linalg.norm(reg.to_3d(TOP.project(X), SIDE.project(X)) - X, axis=1)
    assert np.sqrt(np.mean(err ** 2)) <= 0.1


@pytest.mark.parametrize("form, limit_mm", [("thesis", 1.0), ("offset", 0.2)])
def test_registration_with_pixel_noise_degrades_gracefully(form, limit_mm):
    tops, sides, boards = _views(noise=8.0, seed=1)
    reg = register_chessboard(tops, sides, boards, PATTERN, form=form)
    assert reg.n_points >= 300
    assert 0.0 < max(reg.error_std_mm) < limit_mm


def test_exact_correspondences_recover_the_transform():
    X = np.random.default_rng(2).uniform(-10, 10, (40, 3))
    for form in ("thesis", "offset"):
        reg = register_points(TOP.project(X), SIDE.project(X), X, form=form)
        assert max(reg.error_rms_mm) < 1e-9


def test_planar_points_are_rejected_as_degenerate():
    X = np.random.default_rng(3).uniform(-10, 10, (20, 3))
    X[:, 2] = 0.0
    X[:, 1] = 0.5 * X[:, 0]                                  # all on one line in x-y and z=0: rank-deficient
    with pytest.raises(ValueError, match="degenerate"):
        fit_transform(stack_views(TOP.project(X), SIDE.project(X)), X.T)


def test_bad_arguments():
    with pytest.raises(ValueError, match="top_px"):
        stack_views(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="T must be"):
        to_3d(np.zeros((2, 4)), np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="pattern"):
        chessboard_corners(np.zeros((480, 640, 3), np.uint8), (1, 5))
    with pytest.raises(ValueError, match="image_bgr"):
        chessboard_corners(np.zeros((480, 640), np.float32), PATTERN)
    assert chessboard_corners(np.full((480, 640, 3), 128, np.uint8), PATTERN) is None
    with pytest.raises(ValueError, match="found in both views"):
        blank = np.full((480, 640, 3), 200, np.uint8)
        register_chessboard([blank] * 3, [blank] * 3, [board_points(np.zeros(3))] * 3, PATTERN)
