"""Input checks and the pixel <-> millimetre mapping shared by the vision functions.

Camera convention (docs/architecture.md): image columns run along +x, image *up* is +y, so a pixel
(u, v) maps to ``x_mm = (u - u0) * mm_per_px`` and ``y_mm = (v0 - v) * mm_per_px`` with
(u0, v0) the base point's pixel. Pixel centres sit at integer coordinates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MIN_SIDE_PX = 16
"""Smaller images cannot hold a catheter view; they are rejected as empty."""


def check_bgr(image_bgr: object, name: str = "image_bgr") -> np.ndarray:
    """Return ``image_bgr`` as a C-contiguous H×W×3 uint8 array, or raise ValueError.

    Everything OpenCV would choke on deep inside (wrong type, dtype, channel count,
    an empty array) is caught here with a message that names the parameter.
    """
    if not isinstance(image_bgr, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(image_bgr).__name__}")
    if image_bgr.dtype != np.uint8:
        raise ValueError(f"{name} must have dtype uint8, got {image_bgr.dtype}")
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise ValueError(f"{name} must be an H×W×3 BGR image, got shape {image_bgr.shape}")
    if image_bgr.shape[0] < MIN_SIDE_PX or image_bgr.shape[1] < MIN_SIDE_PX:
        raise ValueError(f"{name} is empty or too small: shape {image_bgr.shape}")
    return np.ascontiguousarray(image_bgr)


@dataclass(frozen=True)
class PixelFrame:
    """Camera calibration: pixel size and the base point's pixel (u0, v0)."""

    mm_per_px: float
    base_px: tuple[float, float]

    @classmethod
    def checked(cls, mm_per_px: object, base_px: object) -> "PixelFrame":
        """Validate the calibration arguments (ValueError naming the parameter)."""
        try:
            scale = float(mm_per_px)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ValueError(f"mm_per_px must be a number, got {mm_per_px!r}") from None
        if not math.isfinite(scale) or scale <= 0.0:
            raise ValueError(f"mm_per_px must be finite and > 0, got {mm_per_px!r}")
        try:
            u0, v0 = (float(c) for c in base_px)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise ValueError(f"base_px must be a pair of numbers (u, v), got {base_px!r}") from None
        if not (math.isfinite(u0) and math.isfinite(v0)):
            raise ValueError(f"base_px must be finite, got {base_px!r}")
        return cls(scale, (u0, v0))

    def to_mm(self, u: np.ndarray | float, v: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates -> (x_mm, y_mm) in the base frame."""
        u0, v0 = self.base_px
        return (np.asarray(u, dtype=float) - u0) * self.mm_per_px, (v0 - np.asarray(v, dtype=float)) * self.mm_per_px

    def to_px(self, x_mm: np.ndarray | float, y_mm: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(x_mm, y_mm) in the base frame -> pixel coordinates (u, v)."""
        u0, v0 = self.base_px
        return u0 + np.asarray(x_mm, dtype=float) / self.mm_per_px, v0 - np.asarray(y_mm, dtype=float) / self.mm_per_px


def redness(image_bgr: np.ndarray) -> np.ndarray:
    """Saturated-red score per pixel, uint8: R - max(G, B), clipped at 0."""
    b, g, r = cv2.split(image_bgr)
    return cv2.subtract(r, cv2.max(g, b))


def greenness(image_bgr: np.ndarray) -> np.ndarray:
    """Saturated-green score per pixel, uint8: G - max(R, B), clipped at 0."""
    b, g, r = cv2.split(image_bgr)
    return cv2.subtract(g, cv2.max(r, b))


def blueness(image_bgr: np.ndarray) -> np.ndarray:
    """Saturated-blue score per pixel, uint8: B - max(G, R), clipped at 0 (the tissue marker)."""
    b, g, r = cv2.split(image_bgr)
    return cv2.subtract(b, cv2.max(g, r))


def colourfulness(image_bgr: np.ndarray) -> np.ndarray:
    """Channel spread per pixel, uint8: max(B, G, R) - min(B, G, R); high on saturated discs,
    near 0 on the grey catheter and background."""
    b, g, r = cv2.split(image_bgr)
    return cv2.subtract(cv2.max(cv2.max(b, g), r), cv2.min(cv2.min(b, g), r))


def weighted_centroid(weights: np.ndarray, u_offset: int = 0, v_offset: int = 0) -> tuple[float, float] | None:
    """Centroid (u, v) of a non-negative weight patch whose top-left pixel is (u_offset, v_offset)."""
    m = cv2.moments(weights.astype(np.float32, copy=False))
    if m["m00"] <= 0.0:
        return None
    return u_offset + m["m10"] / m["m00"], v_offset + m["m01"] / m["m00"]
