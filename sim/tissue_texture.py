"""Tissue-coloured test frames for the vision path: a textured pink wall and a blue disc.

Real cardiac tissue fills part of the camera's view with a mottled pink whose darker flecks
are quite red. ``paint_tissue`` paints such a wall over a rendered frame: every pixel on the
far side of a line (the tissue surface) gets a pink with smooth blotches (``texture`` ×
the blotch σ) and pixel noise, and the wall carries a saturated blue disc (the tissue marker
the camera tracks). The tissue lies *behind* what the frame shows in front of it: a pixel is
repainted in proportion to how bright it is in every channel (the background fully, the dark
catheter and the saturated markers not at all, their anti-aliased rims in between). Pure: the
frame in, a new frame out; everything random from ``rng``.
"""
from __future__ import annotations

import cv2
import numpy as np

PINK_BGR = (150.0, 115.0, 225.0)
"""Mean tissue pink (B, G, R)."""
BLOTCH_BGR = (25.0, 25.0, 15.0)
"""σ of the blotches per channel (they darken all three together: deeper pink)."""
BLUE_BGR = (230, 40, 20)
FRONT_LOW, FRONT_HIGH = 60.0, 150.0
"""A pixel whose darkest channel is below ``FRONT_LOW`` is in front of the tissue (catheter,
markers) and kept; above ``FRONT_HIGH`` it is background and repainted; blended between."""


def paint_tissue(image_bgr: np.ndarray, point_px: tuple[float, float], normal_px: tuple[float, float],
                 rng: np.random.Generator, texture: float = 1.0, blotch_px: int = 8,
                 disc_px: tuple[int, int] | None = None, disc_radius_px: int = 10) -> np.ndarray:
    """``image_bgr`` with tissue on the side of the line through ``point_px`` opposite its
    normal ``normal_px`` (image axes, pointing out of the tissue), a blue disc at ``disc_px``
    (default: 40 px into the tissue from ``point_px``)."""
    h, w = image_bgr.shape[:2]
    n = np.asarray(normal_px, float)
    n = n / np.linalg.norm(n)
    vv, uu = np.mgrid[0:h, 0:w]
    inside = (uu - point_px[0]) * n[0] + (vv - point_px[1]) * n[1] < 0
    coarse = rng.normal(0.0, 1.0, (h // blotch_px + 2, w // blotch_px + 2)).astype(np.float32)
    tex = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)[..., None]
    pink = np.asarray(PINK_BGR, np.float32) + texture * np.asarray(BLOTCH_BGR, np.float32) * tex
    pink += rng.normal(0.0, 3.0, pink.shape).astype(np.float32)
    low = image_bgr.min(axis=2).astype(np.float32)
    alpha = (np.clip((low - FRONT_LOW) / (FRONT_HIGH - FRONT_LOW), 0.0, 1.0) * inside)[..., None]
    out = np.clip(alpha * pink + (1.0 - alpha) * image_bgr, 0, 255).astype(np.uint8)
    if disc_px is None:
        disc_px = (int(round(point_px[0] - 40 * n[0])), int(round(point_px[1] - 40 * n[1])))
    cv2.circle(out, disc_px, disc_radius_px, BLUE_BGR, -1, cv2.LINE_AA)
    return out


__all__ = ["paint_tissue", "PINK_BGR", "BLUE_BGR"]
