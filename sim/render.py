"""Camera frames of the simulated bench, with pixel-space ground truth.

:func:`render_frame` is pure: it draws one 8-bit BGR frame of the catheter shape it is given
(no World import) and returns the truth of that frame. Scene, back to front:

- a light, slightly vignetted background and the sheath (a pale tube along -x up to the base);
- the tissue (when given): a pink slab behind its surface line;
- the catheter: a dark tube of the given diameter along the centerline, its last
  ``tip_length`` of arc length (the rigid ablation tip) a lighter dark grey with a rounded end;
- two saturated red discs at the proximal and distal marker positions;
- a green disc on the base point;
- then Gaussian optical blur and sensor noise (read noise + signal-dependent shot noise).

Drawing uses OpenCV's anti-aliased primitives at 1/16 px resolution (``shift=4``), so edges and
centroids are sub-pixel accurate. OpenCV's anti-aliased fills spread every edge outwards by
about 0.6 px (measured: a disc of radius r px covers the area of radius r + 0.6); outlines are
drawn that much inside so the tube and discs keep their true size. Blur and noise are
symmetric, so they do not move centroids. Image conventions: see :mod:`sim.camera`.

Cost: about 1-2 ms per 640×480 frame. The noise comes from a fixed bank of unit-normal
samples (generated once) cropped at offsets drawn from ``rng`` each frame, scaled per pixel
by the sensor model's σ: a frame-to-frame independent look at a fraction of the cost of
drawing 0.9 M normal samples per frame.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from sim.camera import CameraConfig

SHIFT = 4
"""Fractional bits of the OpenCV drawing coordinates (1/16 px)."""
_SCALE = 1 << SHIFT
AA_SPREAD_PX = 0.6
"""Outward spread of OpenCV's anti-aliased edges, px (measured; compensated in every outline)."""
MARKER_NAMES = ("proximal", "distal")
_NOISE_PAD = 96


@dataclass(frozen=True)
class RenderStyle:
    """Scene appearance. Colours are BGR 0-255; sizes in m."""

    background_bgr: tuple[int, int, int] = (208, 210, 212)
    sheath_bgr: tuple[int, int, int] = (185, 172, 158)
    sheath_diameter: float = 3.3e-3
    """Sheath outer diameter (≈ 10 Fr), m."""
    tissue_bgr: tuple[int, int, int] = (165, 168, 206)
    tissue_thickness: float = 8e-3
    """Depth of the drawn tissue slab behind its surface, m."""
    catheter_bgr: tuple[int, int, int] = (44, 41, 38)
    rigid_tip_bgr: tuple[int, int, int] = (66, 66, 68)
    marker_bgr: tuple[int, int, int] = (24, 18, 232)
    marker_diameter: float | None = None
    """Red disc diameter, m; None = the catheter diameter."""
    base_bgr: tuple[int, int, int] = (40, 185, 46)
    base_diameter: float = 3.5e-3
    """Green base disc diameter, m."""


DEFAULT_STYLE = RenderStyle()


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one rendered frame, in pixels (u, v) and in the base frame (m, rad)."""

    centerline_px: np.ndarray = field(compare=False)
    """N×2 pixel coordinates of the catheter axis, base point to distal end of the rigid tip."""
    markers_px: dict[str, tuple[float, float]]
    """Marker disc centres, keys ``proximal`` and ``distal``."""
    base_px: tuple[float, float]
    tip_px: tuple[float, float]
    """Distal end of the rigid tip, px."""
    tip: tuple[float, float, float]
    """(x, y, phi) of the distal end of the rigid tip: m, m, rad (counter-clockwise from +x)."""
    marker_angle: float
    """Direction proximal -> distal marker, rad, base frame (what a marker tracker reports)."""
    mm_per_px: float
    diameter_px: float
    """Catheter diameter in pixels."""
    tissue_px: tuple[tuple[float, float], tuple[float, float]] | None
    """Tissue surface: a point on it (px) and its unit normal in image axes (du, dv); None = no tissue."""
    markers_visible: bool
    """Both marker discs lie wholly inside the image."""
    stamp: float | None = None
    """Exposure time, s, when the caller gave one."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (``angle_deg`` fields added for readers)."""
        return {
            "stamp": self.stamp,
            "mm_per_px": self.mm_per_px,
            "base_px": list(self.base_px),
            "markers_px": {k: list(v) for k, v in self.markers_px.items()},
            "tip_px": list(self.tip_px),
            "tip": list(self.tip),
            "tip_angle_deg": math.degrees(self.tip[2]),
            "marker_angle_deg": math.degrees(self.marker_angle),
            "diameter_px": self.diameter_px,
            "centerline_px": self.centerline_px.tolist(),
            "tissue_px": None if self.tissue_px is None else [list(self.tissue_px[0]), list(self.tissue_px[1])],
            "markers_visible": self.markers_visible,
        }


def render_frame(
    centerline: np.ndarray,
    tip_length: float,
    diameter: float,
    markers: Mapping[str, Any],
    tissue: tuple[Any, Any] | None,
    camera: CameraConfig,
    rng: np.random.Generator | None = None,
    *,
    blur: bool = True,
    style: RenderStyle = DEFAULT_STYLE,
    stamp: float | None = None,
) -> tuple[np.ndarray, FrameTruth]:
    """Draw one camera frame of the catheter; returns ``(bgr, truth)``.

    centerline: N×2 points (m, base frame) from the base point to the distal end of the rigid
        tip, N ≥ 2. tip_length: arc length (m) of the rigid tip at the distal end of it.
    diameter: catheter outer diameter, m (7 Fr = 2.33e-3).
    markers: ``{"proximal": (x, y), "distal": (x, y)}``, m.
    tissue: ``(point, normal)`` of the tissue surface, m; the normal points out of the tissue
        (toward the catheter); None draws no tissue.
    rng: sensor noise source; None renders a noise-free frame. blur: apply ``camera.blur_sigma_px``.
    """
    c = _checked_centerline(centerline)
    seg = np.hypot(*np.diff(c, axis=0).T)
    length = float(seg.sum())
    _check_length("diameter", diameter, upper=0.05)
    if not (math.isfinite(tip_length) and 0.0 <= tip_length < length):
        raise ValueError(f"tip_length must be in [0, centerline length {length:.4g} m), got {tip_length!r}")
    marker_m = _checked_markers(markers)
    surface = _checked_tissue(tissue)

    s = camera.metres_per_px
    c_px = camera.to_px(c)
    r_px = 0.5 * diameter / s
    img = _background(camera, style).copy()

    tissue_px = None
    if surface is not None:
        point, normal = surface
        tissue_px = _draw_tissue(img, point, normal, camera, style)

    arc_px = np.concatenate([[0.0], np.cumsum(seg)]) / s
    _fill(img, _tube_outline(c_px, arc_px, r_px), style.catheter_bgr)
    if tip_length > 0.0:
        start = _point_at(c_px, arc_px, arc_px[-1] - tip_length / s)
        rigid = np.vstack([start[0], c_px[start[1]:]])
        _fill(img, _tube_outline(rigid, np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(rigid, axis=0).T))]),
                                 r_px), style.rigid_tip_bgr)

    marker_r_px = 0.5 * (style.marker_diameter or diameter) / s
    markers_px = {name: tuple(float(q) for q in camera.to_px(marker_m[name])) for name in MARKER_NAMES}
    for name in MARKER_NAMES:
        _disc(img, markers_px[name], marker_r_px, style.marker_bgr)
    _disc(img, camera.base_px, 0.5 * style.base_diameter / s, style.base_bgr)

    if blur and camera.blur_sigma_px > 0.0:
        img = cv2.GaussianBlur(img, (0, 0), camera.blur_sigma_px)
    if rng is not None:
        img = _add_sensor_noise(img, camera, rng)

    d = c[-1] - c[-2]
    vm = marker_m["distal"] - marker_m["proximal"]
    h, w = img.shape[:2]
    visible = all(marker_r_px <= u <= w - 1 - marker_r_px and marker_r_px <= v <= h - 1 - marker_r_px
                  for u, v in markers_px.values())
    truth = FrameTruth(
        centerline_px=c_px,
        markers_px=markers_px,
        base_px=camera.base_px,
        tip_px=(float(c_px[-1, 0]), float(c_px[-1, 1])),
        tip=(float(c[-1, 0]), float(c[-1, 1]), math.atan2(d[1], d[0])),
        marker_angle=math.atan2(vm[1], vm[0]),
        mm_per_px=camera.mm_per_px,
        diameter_px=2.0 * r_px,
        tissue_px=tissue_px,
        markers_visible=visible,
        stamp=stamp,
    )
    return img, truth


# -- drawing -------------------------------------------------------------------------------

def _fixed(points_px: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(points_px) * _SCALE).astype(np.int32)


def _fill(img: np.ndarray, outline_px: np.ndarray, bgr: tuple[int, int, int]) -> None:
    cv2.fillPoly(img, [_fixed(outline_px)], bgr, cv2.LINE_AA, SHIFT)


def _disc(img: np.ndarray, centre_px: tuple[float, float], radius_px: float, bgr: tuple[int, int, int]) -> None:
    centre = (int(round(centre_px[0] * _SCALE)), int(round(centre_px[1] * _SCALE)))
    radius = int(round(max(radius_px - AA_SPREAD_PX, 0.25) * _SCALE))
    cv2.circle(img, centre, radius, bgr, -1, cv2.LINE_AA, SHIFT)


def _tube_outline(axis_px: np.ndarray, arc_px: np.ndarray, radius_px: float) -> np.ndarray:
    """Closed outline of a tube of ``radius_px`` around a polyline (arc lengths ``arc_px``),
    flat at its start and with a rounded end whose apex is the polyline's last point."""
    r = max(radius_px - AA_SPREAD_PX, 0.25)
    if arc_px[-1] > radius_px:  # the dome's centre sits one radius short of the end
        end, k = _point_at(axis_px, arc_px, arc_px[-1] - radius_px)
        axis_px = np.vstack([axis_px[:k], end])
    t = np.gradient(axis_px, axis=0)
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-12)[:, None]
    n = np.stack([-t[:, 1], t[:, 0]], axis=1)
    # half circle from the left side (+n) through the end tangent to the right side (-n)
    a0 = math.atan2(n[-1, 1], n[-1, 0])
    ang = a0 - np.linspace(0.0, math.pi, 15)[1:-1]
    cap = axis_px[-1] + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return np.concatenate([axis_px + r * n, cap, (axis_px - r * n)[::-1]])


def _point_at(points: np.ndarray, arc: np.ndarray, s0: float) -> tuple[np.ndarray, int]:
    """Point at arc length ``s0`` along a polyline and the index of the first vertex beyond it."""
    k = int(np.searchsorted(arc, s0, side="right"))
    k = min(max(k, 1), len(arc) - 1)
    f = (s0 - arc[k - 1]) / max(arc[k] - arc[k - 1], 1e-15)
    return points[k - 1] + f * (points[k] - points[k - 1]), k


def _draw_tissue(img: np.ndarray, point: np.ndarray, normal: np.ndarray, camera: CameraConfig,
                 style: RenderStyle) -> tuple[tuple[float, float], tuple[float, float]]:
    tangent = np.array([-normal[1], normal[0]])
    reach = 4.0 * max(camera.width, camera.height) * camera.metres_per_px  # well past the image edges
    back = point - style.tissue_thickness * normal
    quad = np.array([point + reach * tangent, point - reach * tangent, back - reach * tangent, back + reach * tangent])
    q = camera.to_px(quad)
    # the surface edge is the true boundary: keep it exact, let the far side carry the AA spread
    n_img = np.array([normal[0], -normal[1]])
    q[:2] -= AA_SPREAD_PX * n_img
    _fill(img, q, style.tissue_bgr)
    p_px = camera.to_px(point)
    return (float(p_px[0]), float(p_px[1])), (float(n_img[0]), float(n_img[1]))


@functools.lru_cache(maxsize=8)
def _background(camera: CameraConfig, style: RenderStyle) -> np.ndarray:
    """The static part of the scene: vignetted background and the sheath. Read-only, cached."""
    h, w = camera.height, camera.width
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
    gain = 1.0 - camera.vignetting * r2
    img = (gain[..., None] * np.array(style.background_bgr, np.float32)).round().astype(np.uint8)
    u0, v0 = camera.base_px
    r = 0.5 * style.sheath_diameter / camera.metres_per_px - AA_SPREAD_PX
    far = -4.0 * w
    cv2.fillPoly(img, [_fixed(np.array([[far, v0 - r], [u0, v0 - r], [u0, v0 + r], [far, v0 + r]]))],
                 style.sheath_bgr, cv2.LINE_AA, SHIFT)
    img.setflags(write=False)
    return img


# -- sensor noise --------------------------------------------------------------------------

# Fixed-point noise arithmetic (int16/uint8 is ~3x faster than float32 here):
# unit noise × _UNIT_ONE, σ × _SIGMA_ONE, product scaled back to whole DN.
_UNIT_ONE = 1024
_SIGMA_ONE = 16


@functools.lru_cache(maxsize=4)
def _noise_bank(height: int, width: int) -> np.ndarray:
    """Unit-normal samples (× _UNIT_ONE, int16), a margin larger than the image on each axis."""
    unit = np.random.default_rng(20140101).standard_normal((height + _NOISE_PAD, width + _NOISE_PAD, 3))
    bank = np.round(np.clip(unit, -6.0, 6.0) * _UNIT_ONE).astype(np.int16)
    bank.setflags(write=False)
    return bank


@functools.lru_cache(maxsize=8)
def _sigma_lut(read_noise_dn: float, electrons_per_dn: float) -> np.ndarray:
    """σ of the sensor noise for each 8-bit signal level, read noise ⊕ shot noise (DN × _SIGMA_ONE)."""
    level = np.arange(256, dtype=np.float64)
    sigma = np.sqrt(read_noise_dn**2 + level / electrons_per_dn)
    return np.clip(np.round(sigma * _SIGMA_ONE), 0, 255).astype(np.uint8).reshape(1, 256)


def _add_sensor_noise(img: np.ndarray, camera: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    dy, dx = (int(k) for k in rng.integers(0, _NOISE_PAD + 1, size=2))
    flip = int(rng.integers(-1, 3))  # cv2.flip code: -1 both axes, 0 vertical, 1 horizontal; 2 = none
    unit = _noise_bank(h, w)[dy:dy + h, dx:dx + w]
    unit = cv2.flip(unit, flip) if flip < 2 else np.ascontiguousarray(unit)
    sigma = cv2.LUT(img, _sigma_lut(camera.read_noise_dn, camera.electrons_per_dn))
    noise = cv2.multiply(unit, sigma, scale=1.0 / (_UNIT_ONE * _SIGMA_ONE), dtype=cv2.CV_16S)
    return cv2.add(img, noise, dtype=cv2.CV_8U)


# -- input checks --------------------------------------------------------------------------

def _checked_centerline(centerline: Any) -> np.ndarray:
    c = np.asarray(centerline, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 2:
        raise ValueError(f"centerline must be an N×2 array with N >= 2, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("centerline must be finite")
    if np.any(np.hypot(*np.diff(c, axis=0).T) <= 0.0):
        raise ValueError("centerline has repeated consecutive points")
    return c


def _check_length(name: str, value: float, upper: float) -> None:
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and 0.0 < value <= upper):
        raise ValueError(f"{name} must be a length in (0, {upper}] m, got {value!r}")


def _checked_markers(markers: Mapping[str, Any]) -> dict[str, np.ndarray]:
    if not isinstance(markers, Mapping) or set(markers) != set(MARKER_NAMES):
        raise ValueError(f"markers must map exactly {MARKER_NAMES} to (x, y) in m, got {markers!r}")
    out = {}
    for name in MARKER_NAMES:
        p = np.asarray(markers[name], dtype=float)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"markers[{name!r}] must be a finite (x, y) in m, got {markers[name]!r}")
        out[name] = p
    return out


def _checked_tissue(tissue: tuple[Any, Any] | None) -> tuple[np.ndarray, np.ndarray] | None:
    if tissue is None:
        return None
    try:
        point, normal = (np.asarray(v, dtype=float) for v in tissue)
    except (TypeError, ValueError):
        raise ValueError(f"tissue must be (point, normal) or None, got {tissue!r}") from None
    if point.shape != (2,) or normal.shape != (2,) or not (np.all(np.isfinite(point)) and np.all(np.isfinite(normal))):
        raise ValueError(f"tissue point and normal must be finite (x, y) pairs, got {tissue!r}")
    norm = float(np.hypot(*normal))
    if norm < 1e-12:
        raise ValueError("tissue normal must be non-zero")
    return point, normal / norm


__all__ = ["AA_SPREAD_PX", "DEFAULT_STYLE", "FrameTruth", "MARKER_NAMES", "RenderStyle", "render_frame"]
