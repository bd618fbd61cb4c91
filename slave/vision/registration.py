"""Two-camera registration to the stage's global frame (thesis §2.2.1, eqs 2.1-2.3).

A top camera sees the (x, y) plane and a side camera the (x, z) plane. A chessboard fixed to
the X-Y-Z stage is moved in steps along each axis; at every step both cameras image it, the
inner corners are found with OpenCV (``findChessboardCorners`` + ``cornerSubPix``) and put in
the same order as their known global coordinates C. Stacking each point's top-view pixel
(x_t, y_t) over its side-view pixel (x_s, z_s) gives Q (4×j, eq 2.1); the 3×4 matrix T with
least ||T Q - C|| (eq 2.2) then maps any point seen in both views to 3D (eq 2.3).

T has no offset column, yet an affine camera pair is represented exactly: x is seen by both
cameras, and that redundancy lets a linear combination of the four image coordinates make
the constant terms. That combination is a difference of two nearly equal terms, so corner
noise is amplified (measured: ~15× for two cameras 1° off their axes with the board
≈ 40 px from the image centre). ``form="offset"`` uses Q = [x_t, y_t, z_s, 1] instead: also a
3×4 least-squares map, exact for the same cameras, and well conditioned.

Corner order: OpenCV returns a board's corners row by row, but starting from whichever end
and side suits the view (a camera that sees the board mirrored reads its columns backwards).
The order for each camera is fixed here by geometry: between two stage steps the corners move
by one common shift, and over all steps only one of the grid's four readings is consistent
with an affine camera (see ``_orient``).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from slave.vision.image import check_bgr

SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


def chessboard_corners(image_bgr: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Inner corners (N×2 px, sub-pixel, OpenCV's row-major order) of a chessboard with
    ``pattern`` = (corners per row, rows); None when the board is not found."""
    image = check_bgr(image_bgr)
    cols, rows = _check_pattern(pattern)
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    ok, corners = cv2.findChessboardCorners(gray, (cols, rows),
                                            cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok or corners is None or len(corners) != cols * rows:
        return None
    spacing = float(np.min(np.hypot(*np.diff(corners.reshape(-1, 2), axis=0).T)))
    win = int(max(2, min(11, spacing // 3)))
    corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), SUBPIX_CRITERIA)
    return corners.reshape(-1, 2).astype(float)


def _check_pattern(pattern: Sequence[int]) -> tuple[int, int]:
    try:
        cols, rows = (int(p) for p in pattern)
    except (TypeError, ValueError):
        raise ValueError(f"pattern must be (corners per row, rows), got {pattern!r}") from None
    if cols < 3 or rows < 3:          # OpenCV's detector needs at least 3 corners each way
        raise ValueError(f"pattern needs at least 3×3 inner corners, got {pattern!r}")
    return cols, rows


FORMS = ("thesis", "offset")


def stack_views(top_px: np.ndarray, side_px: np.ndarray, form: str = "thesis") -> np.ndarray:
    """Q (4×j) from j top-view and side-view pixels: rows x_t, y_t, x_s, z_s (eq 2.1), or
    x_t, y_t, z_s, 1 for ``form="offset"``."""
    top, side = np.asarray(top_px, dtype=float), np.asarray(side_px, dtype=float)
    if top.ndim != 2 or top.shape[1] != 2 or side.shape != top.shape:
        raise ValueError(f"top_px and side_px must both be j×2, got {top.shape} and {side.shape}")
    if form == "thesis":
        return np.vstack([top.T, side.T])
    if form == "offset":
        return np.vstack([top.T, side[:, 1], np.ones(len(side))])
    raise ValueError(f"form must be one of {FORMS}, got {form!r}")


def fit_transform(Q: np.ndarray, C: np.ndarray) -> np.ndarray:
    """The 3×4 T minimising ||T Q - C|| (eq 2.2), by linear least squares."""
    Q, C = np.asarray(Q, dtype=float), np.asarray(C, dtype=float)
    if Q.ndim != 2 or Q.shape[0] != 4 or C.shape != (3, Q.shape[1]):
        raise ValueError(f"Q must be 4×j and C 3×j, got {Q.shape} and {C.shape}")
    if Q.shape[1] < 4 or np.linalg.matrix_rank(Q) < 4:
        raise ValueError("registration points are degenerate: need at least 4 non-planar points seen in both views")
    T, *_ = np.linalg.lstsq(Q.T, C.T, rcond=None)
    return T.T


def to_3d(T: np.ndarray, top_px: np.ndarray, side_px: np.ndarray, form: str = "thesis") -> np.ndarray:
    """3D points (N×3, C's units) of points seen at ``top_px`` and ``side_px`` (eq 2.3)."""
    Q = stack_views(top_px, side_px, form)
    T = np.asarray(T, dtype=float)
    if T.shape != (3, 4):
        raise ValueError(f"T must be 3×4, got {T.shape}")
    return (T @ Q).T


@dataclass(frozen=True)
class Registration:
    """Outcome of a registration: T and its error per axis on the registration points (mm)."""

    T: np.ndarray
    form: str
    n_points: int
    error_std_mm: tuple[float, float, float]
    error_rms_mm: tuple[float, float, float]
    error_max_mm: float

    def to_3d(self, top_px: np.ndarray, side_px: np.ndarray) -> np.ndarray:
        return to_3d(self.T, top_px, side_px, self.form)

    def summary(self) -> dict:
        return {"form": self.form, "n_points": self.n_points, "error_std_mm": list(self.error_std_mm),
                "error_rms_mm": list(self.error_rms_mm), "error_max_mm": self.error_max_mm,
                "T": self.T.tolist()}


def register_points(top_px: np.ndarray, side_px: np.ndarray, C: np.ndarray, form: str = "thesis") -> Registration:
    """Fit T to corresponding pixels and global points (C: j×3, mm) and measure its error."""
    Q = stack_views(top_px, side_px, form)
    Cm = np.asarray(C, dtype=float)
    if Cm.shape != (Q.shape[1], 3):
        raise ValueError(f"C must be j×3 matching the {Q.shape[1]} image points, got {Cm.shape}")
    T = fit_transform(Q, Cm.T)
    err = to_3d(T, top_px, side_px, form) - Cm
    return Registration(T, form, len(Cm), tuple(float(e) for e in err.std(axis=0)),
                        tuple(float(e) for e in np.sqrt((err ** 2).mean(axis=0))),
                        float(np.max(np.linalg.norm(err, axis=1))))


def _readings(pts: np.ndarray, pattern: tuple[int, int]) -> list[np.ndarray]:
    """The four row-major readings of a corner grid: as found, columns reversed, rows
    reversed, both (= the whole list reversed)."""
    cols, rows = pattern
    g = pts.reshape(rows, cols, 2)
    return [g.reshape(-1, 2), g[:, ::-1].reshape(-1, 2), g[::-1].reshape(-1, 2), g[::-1, ::-1].reshape(-1, 2)]


def _orient(corner_sets: list[np.ndarray], board_sets: list[np.ndarray],
            pattern: tuple[int, int]) -> list[np.ndarray]:
    """Put one camera's corner sets in the order of the board points.

    Step to step, the reading nearest the previous set (after removing the common shift of
    the centroid) is kept; then of the four readings of the whole sequence the one that fits
    an affine camera (image = A [C; 1]) best is returned."""
    ordered = [corner_sets[0]]
    for pts in corner_sets[1:]:
        prev = ordered[-1]
        shift = pts.mean(axis=0) - prev.mean(axis=0)
        ordered.append(min(_readings(pts, pattern), key=lambda r: float(np.linalg.norm(r - (prev + shift)))))

    board = np.vstack(board_sets)
    A = np.hstack([board, np.ones((len(board), 1))])

    def residual(sets: list[np.ndarray]) -> float:
        img = np.vstack(sets)
        coef, *_ = np.linalg.lstsq(A, img, rcond=None)
        return float(np.linalg.norm(A @ coef - img))

    candidates = [[_readings(p, pattern)[k] for p in ordered] for k in range(4)]
    return min(candidates, key=residual)


def register_chessboard(top_images: Sequence[np.ndarray], side_images: Sequence[np.ndarray],
                        board_points: Sequence[np.ndarray], pattern: tuple[int, int],
                        form: str = "thesis") -> Registration:
    """Register from chessboard views at several stage steps (thesis §2.2.1, steps 1-4).

    ``board_points[k]``: the corners' global coordinates (N×3, mm) at step k, in OpenCV's
    row-major corner order for ``pattern``. Steps where either view misses the board are
    skipped; at least two non-coplanar steps must remain.
    """
    if not (len(top_images) == len(side_images) == len(board_points)) or len(top_images) == 0:
        raise ValueError("top_images, side_images and board_points must be non-empty and of equal length")
    cols, rows = _check_pattern(pattern)
    tops, sides, boards = [], [], []
    for top, side, pts in zip(top_images, side_images, board_points):
        pts = np.asarray(pts, dtype=float)
        if pts.shape != (cols * rows, 3):
            raise ValueError(f"each board_points entry must be {cols * rows}×3, got {pts.shape}")
        ct, cs = chessboard_corners(top, (cols, rows)), chessboard_corners(side, (cols, rows))
        if ct is None or cs is None:
            continue
        tops.append(ct)
        sides.append(cs)
        boards.append(pts)
    if len(boards) < 2:
        raise ValueError(f"the chessboard was found in both views at only {len(boards)} step(s)")
    tops, sides = _orient(tops, boards, (cols, rows)), _orient(sides, boards, (cols, rows))
    return register_points(np.vstack(tops), np.vstack(sides), np.vstack(boards), form)
