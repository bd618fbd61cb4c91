"""The tissue's position from the saturated blue disc marker fixed to it.

On the bench the camera sees the moving tissue beside the catheter; a blue disc is fixed to
the tissue (blue: neither the red tip markers' nor the green base disc's tracker takes it for
theirs, and pink tissue scores low on blue). The blue score B − max(G, R) is thresholded on a
subsampled copy, the largest region is the disc and is measured at full resolution, and its centroid (weighted by the score, so blurred edges count in
proportion: sub-pixel) is its position. A disc that touches the image border, is too small, or
is not round (partly hidden by the catheter, which would pull the centroid) gives no position:
``track_tissue`` returns None and ``track_tissue_detailed`` says why.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np

from slave.vision.image import PixelFrame, blueness, check_bgr, weighted_centroid

BLUE_THRESHOLD = 60
"""Blue score (B − max(G, R), 0-255) above which a pixel belongs to the disc: the tissue's pink,
the grey background and catheter and the red and green discs all score below 10."""
WEIGHT_FLOOR = 12
"""Blue score below which a pixel adds no weight to the centroid (camera noise)."""
MIN_AREA_PX = 20
"""Fewer pixels above the threshold are no disc (noise, or a disc nearly hidden)."""
MIN_FILL = 0.80
"""Thresholded area over the ellipse inscribed in the region's bounding box: a whole disc
fills it (≈ 1); a disc the catheter passes over does not."""
MAX_ASPECT = 1.25
"""Longer over shorter bounding-box side beyond which the region is not a whole disc."""
PAD_PX = 3
"""Margin (px) around the region in which the weighted centroid is taken: the blurred edge."""
DETECT_STEP = 4
"""Pixel step of the detection pass (the disc is ~15 px across at the bench's 0.2 mm/px); the
region found there is measured at full resolution."""


class TissueLoss(str, Enum):
    """Why no tissue position was reported."""

    NOT_VISIBLE = "tissue marker not visible"
    AT_BORDER = "tissue marker at the image border"
    TOO_SMALL = "tissue marker too small"
    PARTLY_HIDDEN = "tissue marker partly hidden"


@dataclass(frozen=True)
class TissueTrack:
    """Outcome of one frame. ``reason`` is None exactly when the disc was found."""

    reason: TissueLoss | None
    marker_px: tuple[float, float] | None = None
    marker_mm: tuple[float, float] | None = None
    area_px: int = 0


def track_tissue_detailed(image_bgr: np.ndarray, mm_per_px: float, base_px: tuple[float, float]) -> TissueTrack:
    """Find the tissue's blue disc; see the module docstring. ValueError on bad arguments."""
    img = check_bgr(image_bgr)
    frame = PixelFrame.checked(mm_per_px, base_px)
    height, width = img.shape[:2]
    k = DETECT_STEP
    small = cv2.resize(img, (width // k, height // k), interpolation=cv2.INTER_NEAREST)
    _, coarse = cv2.threshold(blueness(small), BLUE_THRESHOLD, 255, cv2.THRESH_BINARY)
    n, _, stats, _ = cv2.connectedComponentsWithStats(coarse, connectivity=8)
    if n <= 1:
        return TissueTrack(TissueLoss.NOT_VISIBLE)
    j = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    bx, by, bw, bh = (k * int(v) for v in stats[j][:4])
    # the region at full resolution, in a box padded by one detection step and the blur
    pad = k + PAD_PX
    u0, v0 = max(bx - pad, 0), max(by - pad, 0)
    u1, v1 = min(bx + bw + pad, width), min(by + bh + pad, height)
    score = blueness(img[v0:v1, u0:u1])
    _, mask = cv2.threshold(score, BLUE_THRESHOLD, 255, cv2.THRESH_BINARY)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return TissueTrack(TissueLoss.TOO_SMALL)
    j = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h, area = (int(v) for v in stats[j])
    x, y = x + u0, y + v0
    if area < MIN_AREA_PX:
        return TissueTrack(TissueLoss.TOO_SMALL, area_px=area)
    if x == 0 or y == 0 or x + w >= width or y + h >= height:
        return TissueTrack(TissueLoss.AT_BORDER, area_px=area)
    if max(w, h) > MAX_ASPECT * min(w, h) or area < MIN_FILL * math.pi * w * h / 4.0:
        return TissueTrack(TissueLoss.PARTLY_HIDDEN, area_px=area)
    pu0, pv0 = max(x - PAD_PX, u0), max(y - PAD_PX, v0)
    pu1, pv1 = min(x + w + PAD_PX, u1), min(y + h + PAD_PX, v1)
    patch = score[pv0 - v0:pv1 - v0, pu0 - u0:pu1 - u0].astype(np.float32)
    patch[patch < WEIGHT_FLOOR] = 0.0
    c = weighted_centroid(patch, pu0, pv0)
    if c is None:  # cannot happen with a region above the threshold; kept for safety
        return TissueTrack(TissueLoss.NOT_VISIBLE)
    x_mm, y_mm = frame.to_mm(c[0], c[1])
    return TissueTrack(None, marker_px=(float(c[0]), float(c[1])), marker_mm=(float(x_mm), float(y_mm)),
                       area_px=area)


def track_tissue(image_bgr: np.ndarray, mm_per_px: float, base_px: tuple[float, float]) -> dict | None:
    """``{"marker_mm": [x, y], "marker_px": [u, v]}`` of the tissue's blue disc, or None when
    it is not (wholly) visible; ``track_tissue_detailed`` says why."""
    t = track_tissue_detailed(image_bgr, mm_per_px, base_px)
    if t.reason is not None:
        return None
    return {"marker_mm": list(t.marker_mm), "marker_px": list(t.marker_px)}


__all__ = ["track_tissue", "track_tissue_detailed", "TissueTrack", "TissueLoss"]
