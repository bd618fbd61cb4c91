"""Camera frames of the simulated bench, with pixel-space ground truth.

:func:`render_frame` is pure: it draws one 8-bit BGR frame of the catheter shape it is given
(no World import) and returns the truth of that frame. Scene, back to front:

- a light, slightly vignetted background;
- the tissue (when given): a pink slab behind its surface line, and (when given) the saturated
  blue disc marker fixed to it that the slave's tissue tracker follows (blue, so that neither
  the red tip markers' nor the green base disc's tracker can take it for theirs);
- the catheter: a dark tube of the given diameter along the centerline, its last
  ``tip_length`` of arc length (the rigid ablation tip) a lighter dark grey with a rounded end;
- the sheath: a pale tube along -x up to the base point, hiding any part of the centerline
  at x < 0 (the body drawn back into the sheath by base slip);
- two saturated red discs at the proximal and distal marker positions;
- a green disc on the base point;
- then sensor noise (read noise + signal-dependent shot noise).

Every edge gets its analytic coverage, optical blur included, from the exact distance of each
pixel centre to the axis, circle or line it belongs to (see the drawing section below): the
image is the ideal scene blurred with the camera's σ (by a compact smooth-step edge profile of
the Gaussian's variance), and every edge and centroid is where the geometry puts it to
~0.05 px. (OpenCV's anti-aliased polygon
fill moves edges by up to ~0.5 px depending on their slope, and its discs spread ~0.65 px
outward; it is only used here for interiors.) Noise is zero-mean, so it does not move
centroids. Image conventions: see :mod:`sim.camera`.

Cost: about 3 ms of CPU per 640×480 frame (tube ~1 ms, noise ~1 ms). The
noise comes from a fixed bank of unit-normal samples (generated once, 0.1 s) cropped at an
offset drawn from ``rng`` each frame and scaled per pixel by the sensor model's σ: it looks
independent from frame to frame at a fraction of the cost of drawing 0.9 M normal samples
(≈ 9 ms with numpy).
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
MARKER_NAMES = ("proximal", "distal")
_NOISE_PAD = 96


def _check_length(name: str, value: float, upper: float) -> None:
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and 0.0 < value <= upper):
        raise ValueError(f"{name} must be a length in (0, {upper}] m, got {value!r}")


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
    tissue_marker_bgr: tuple[int, int, int] = (196, 72, 28)
    """Saturated blue disc on the tissue."""
    base_diameter: float = 3.5e-3
    """Green base disc diameter, m."""

    def __post_init__(self) -> None:
        for name in ("background_bgr", "sheath_bgr", "tissue_bgr", "catheter_bgr", "rigid_tip_bgr", "marker_bgr",
                     "base_bgr", "tissue_marker_bgr"):
            bgr = getattr(self, name)
            if len(bgr) != 3 or not all(isinstance(v, (int, np.integer)) and 0 <= v <= 255 for v in bgr):
                raise ValueError(f"{name} must be three integers 0-255 (B, G, R), got {bgr!r}")
        for name in ("sheath_diameter", "tissue_thickness", "base_diameter"):
            _check_length(name, getattr(self, name), upper=0.05)
        if self.marker_diameter is not None:
            _check_length("marker_diameter", self.marker_diameter, upper=0.05)


DEFAULT_STYLE = RenderStyle()


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one rendered frame, in pixels (u, v) and in the base frame (m, rad)."""

    centerline_px: np.ndarray = field(compare=False)
    """N×2 pixel coordinates of the catheter axis as given, to the distal end of the rigid tip
    (points at x < 0, drawn back into the sheath, are hidden in the image)."""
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
    tissue_marker_px: tuple[float, float] | None = None
    """Centre of the tissue's blue disc marker, px; None = not drawn."""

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
            "tissue_marker_px": None if self.tissue_marker_px is None else list(self.tissue_marker_px),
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
    tissue_marker: tuple[Any, float] | None = None,
) -> tuple[np.ndarray, FrameTruth]:
    """Draw one camera frame of the catheter; returns ``(bgr, truth)``.

    centerline: N×2 points (m, base frame) from the base point to the distal end of the rigid
        tip, N ≥ 2. tip_length: arc length (m) of the rigid tip at the distal end of it.
    diameter: catheter outer diameter, m (7 Fr = 2.33e-3).
    markers: ``{"proximal": (x, y), "distal": (x, y)}``, m.
    tissue: ``(point, normal)`` of the tissue surface, m; the normal points out of the tissue
        (toward the catheter); None draws no tissue.
    tissue_marker: ``(centre (x, y) m, diameter m)`` of the blue disc on the tissue, or None.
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
    sigma_e = _edge_sigma(camera, blur)
    img = _background(camera, style).copy()

    tissue_px = None
    if surface is not None:
        point, normal = surface
        tissue_px = _draw_tissue(img, point, normal, camera, style, sigma_e)
    tissue_marker_px = None
    if tissue_marker is not None:
        centre, diam = tissue_marker
        centre = np.asarray(centre, dtype=float)
        if centre.shape != (2,) or not np.isfinite(centre).all():
            raise ValueError(f"tissue_marker centre must be a finite (x, y) pair, got {tissue_marker!r}")
        _check_length("tissue_marker diameter", diam, upper=0.02)
        tissue_marker_px = tuple(float(q) for q in camera.to_px(centre))
        _draw_disc(img, tissue_marker_px, 0.5 * diam / s, style.tissue_marker_bgr, sigma_e)

    arc_px = np.concatenate([[0.0], np.cumsum(seg)]) / s
    _draw_tube(img, c_px, arc_px, r_px, arc_px[-1] - tip_length / s, style.catheter_bgr, style.rigid_tip_bgr,
               sigma_e)
    _draw_sheath(img, camera, style, sigma_e)

    marker_r_px = 0.5 * (style.marker_diameter or diameter) / s
    markers_px = {name: tuple(float(q) for q in camera.to_px(marker_m[name])) for name in MARKER_NAMES}
    for name in MARKER_NAMES:
        _draw_disc(img, markers_px[name], marker_r_px, style.marker_bgr, sigma_e)
    _draw_disc(img, camera.base_px, 0.5 * style.base_diameter / s, style.base_bgr, sigma_e)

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
        tissue_marker_px=tissue_marker_px,
    )
    return img, truth


# -- drawing -------------------------------------------------------------------------------
#
# Every edge is drawn with its analytic blurred coverage: a pixel whose centre lies at signed
# distance d (px, > 0 outside) from a straight edge sees a share S(-d) of the inside, where S
# is a smooth step with the variance σ_e² = σ_blur² + 1/12 of the camera's Gaussian blur plus
# the pixel's own square footprint projected on the edge normal (1/12 at any edge slope). S is
# the cubic smoothstep over a width √20·σ_e rather than the Gaussian's Φ: same variance, same
# odd symmetry S(d) + S(-d) = 1 (so every edge position and tube width is exact), but compact
# support and no special function, which keeps the frame cheap. This is the camera's blur of
# the ideal scene without filtering the whole frame; curved edges (tube, discs) are locally
# straight at these radii (≥ 5 px against σ_e ≈ 0.8 px).

def _fixed(points_px: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(points_px) * _SCALE).astype(np.int32)


def _edge_sigma(camera: CameraConfig, blur: bool) -> float:
    """σ_e (px) of the edge profile: blur ⊕ pixel footprint."""
    sigma = camera.blur_sigma_px if blur else 0.0
    return math.sqrt(sigma * sigma + 1.0 / 12.0)


def _reach(sigma_e: float) -> float:
    """Distance from an edge (px) beyond which its profile is exactly 0 or 1."""
    return 0.5 * math.sqrt(20.0) * sigma_e


def _inside(signed_distance: np.ndarray, sigma_e: float) -> np.ndarray:
    """Share of the inside seen by a pixel at ``signed_distance`` (px, > 0 outside) from an edge."""
    x = np.clip(0.5 - signed_distance * (1.0 / (math.sqrt(20.0) * sigma_e)), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _blend(img: np.ndarray, ys: np.ndarray, xs: np.ndarray, alpha: np.ndarray, colour: np.ndarray) -> None:
    """img[ys, xs] ← (1 - α)·img + α·colour (colour: (3,) or (n, 3)); pixels with α = 0 untouched."""
    touched = alpha > 0.0
    flat = img.reshape(-1, 3)
    idx = ys[touched] * img.shape[1] + xs[touched]
    a = alpha[touched, None].astype(np.float32)
    col = np.asarray(colour, np.float32)
    if col.ndim == 2:
        col = col[touched]
    under = flat[idx].astype(np.float32)
    flat[idx] = (under + a * (col - under) + 0.5).astype(np.uint8)


def _draw_disc(img: np.ndarray, centre: tuple[float, float], radius: float, bgr: tuple[int, int, int],
               sigma_e: float) -> None:
    h, w = img.shape[:2]
    reach = radius + _reach(sigma_e)
    x0, y0 = max(int(math.floor(centre[0] - reach)), 0), max(int(math.floor(centre[1] - reach)), 0)
    x1, y1 = min(int(math.ceil(centre[0] + reach)), w - 1), min(int(math.ceil(centre[1] + reach)), h - 1)
    if x1 < x0 or y1 < y0:
        return
    ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
    ys, xs = ys.ravel(), xs.ravel()
    alpha = _inside(np.hypot(xs - centre[0], ys - centre[1]) - radius, sigma_e)
    _blend(img, ys, xs, alpha, np.asarray(bgr, float))


def _draw_tube(img: np.ndarray, axis_px: np.ndarray, arc_px: np.ndarray, radius_px: float, s_rigid_px: float,
               flex_bgr: tuple[int, int, int], rigid_bgr: tuple[int, int, int], sigma_e: float) -> None:
    """Tube of ``radius_px`` around a polyline (arc lengths ``arc_px``).

    The tube is the set of points within ``radius_px`` of the axis, which is first shortened by
    one radius so that the rounded distal end has its apex on the axis's last point. Its core
    (farther than the edge profile reaches inside the wall) is a plain polygon fill. Pixels
    near the wall and around both ends are labelled with a nearby segment (padded strips and
    squares drawn per segment); their distance to the axis is the least over that segment and
    its two neighbours and sets their coverage. Arc length beyond ``s_rigid_px`` gets the rigid
    tip's colour (with the same soft transition)."""
    h, w = img.shape[:2]
    if arc_px[-1] > radius_px:
        end, k = _point_at(axis_px, arc_px, arc_px[-1] - radius_px)
        axis_px = np.vstack([axis_px[:k], end])
        arc_px = np.concatenate([arc_px[:k], [arc_px[-1] - radius_px]])
    reach = _reach(sigma_e)
    pad = radius_px + reach
    lo = np.floor(axis_px.min(axis=0) - pad).astype(int)
    hi = np.ceil(axis_px.max(axis=0) + pad).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], w - 1), min(hi[1], h - 1)
    if x1 < x0 or y1 < y0:
        return  # wholly outside the image

    core = radius_px - reach - 0.5
    if core > 0.5:
        _fill_core(img, axis_px, core, flex_bgr)
        if s_rigid_px < arc_px[-1]:
            start, k = _point_at(axis_px, arc_px, max(s_rigid_px, 0.0))
            _fill_core(img, np.vstack([start, axis_px[k:]]), core, rigid_bgr)

    a = axis_px[:-1]
    d = np.diff(axis_px, axis=0)
    seg_len = np.hypot(d[:, 0], d[:, 1])
    t = d / seg_len[:, None]
    nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
    inner, outer = nrm * max(core - 1.0, 0.0), nrm * pad
    te = t * 1.0  # a pixel of overlap covers the joints between strips
    origin = np.array([x0, y0], dtype=float)
    left = np.stack([a - te + inner, a + d + te + inner, a + d + te + outer, a - te + outer], axis=1)
    right = np.stack([a - te - inner, a + d + te - inner, a + d + te - outer, a - te - outer], axis=1)
    label = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint16 if len(a) < 65535 else np.int32)
    fl, fr = _fixed(left - origin), _fixed(right - origin)
    for k in range(len(a)):
        cv2.fillConvexPoly(label, fl[k], k + 1, cv2.LINE_8, SHIFT)
        cv2.fillConvexPoly(label, fr[k], k + 1, cv2.LINE_8, SHIFT)
    for k, p in ((0, axis_px[0]), (len(a) - 1, axis_px[-1])):  # both rounded ends
        sq = p + pad * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) - origin
        cv2.fillConvexPoly(label, _fixed(sq), k + 1, cv2.LINE_8, SHIFT)

    ys, xs = np.nonzero(label)
    seg = label[ys, xs].astype(np.intp) - 1
    qx, qy = xs + float(x0), ys + float(y0)
    best_d = np.full(len(seg), np.inf)
    best_s = np.zeros(len(seg))
    for step in (-1, 0, 1):
        j = np.clip(seg + step, 0, len(a) - 1)
        rx, ry = qx - a[j, 0], qy - a[j, 1]
        tx, ty = t[j, 0], t[j, 1]
        u = np.clip(rx * tx + ry * ty, 0.0, seg_len[j])
        dist = np.hypot(rx - u * tx, ry - u * ty)
        better = dist < best_d
        best_d[better] = dist[better]
        best_s[better] = arc_px[j[better]] + u[better]
    alpha = _inside(best_d - radius_px, sigma_e)
    keep = alpha > 0.0
    rigid = _inside(s_rigid_px - best_s[keep], sigma_e)[:, None]
    flex = np.asarray(flex_bgr, float)
    colour = flex + rigid * (np.asarray(rigid_bgr, float) - flex)
    _blend(img, ys[keep] + y0, xs[keep] + x0, alpha[keep], colour)


def _fill_core(img: np.ndarray, axis_px: np.ndarray, r: float, bgr: tuple[int, int, int]) -> None:
    """Polygon of the points within ``r`` of a polyline (flat start, rounded end), no anti-aliasing."""
    if len(axis_px) < 2:
        return
    t = np.gradient(axis_px, axis=0)
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-12)[:, None]
    n = np.stack([-t[:, 1], t[:, 0]], axis=1)
    a0 = math.atan2(n[-1, 1], n[-1, 0])
    ang = a0 - np.linspace(0.0, math.pi, 15)[1:-1]  # from +n through the end tangent to -n
    cap = axis_px[-1] + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    outline = np.concatenate([axis_px + r * n, cap, (axis_px - r * n)[::-1]])
    cv2.fillPoly(img, [_fixed(outline)], bgr, cv2.LINE_8, SHIFT)


def _point_at(points: np.ndarray, arc: np.ndarray, s0: float) -> tuple[np.ndarray, int]:
    """Point at arc length ``s0`` along a polyline and the index of the first vertex beyond it."""
    k = int(np.searchsorted(arc, s0, side="right"))
    k = min(max(k, 1), len(arc) - 1)
    f = (s0 - arc[k - 1]) / max(arc[k] - arc[k - 1], 1e-15)
    return points[k - 1] + f * (points[k] - points[k - 1]), k


def _draw_tissue(img: np.ndarray, point: np.ndarray, normal: np.ndarray, camera: CameraConfig,
                 style: RenderStyle, sigma_e: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Tissue slab of ``style.tissue_thickness`` behind its surface line: the inside is a plain
    fill, both long edges get their analytic profile."""
    depth = style.tissue_thickness / camera.metres_per_px
    band = _reach(sigma_e) + 1.0
    if depth < 2.0 * band + 1.0:
        raise ValueError(f"style.tissue_thickness is {depth:.1f} px at this scale; it must be at least "
                         f"{(2.0 * band + 1.0) * camera.mm_per_px:.2f} mm")
    n_img = np.array([normal[0], -normal[1]])
    t_img = np.array([-n_img[1], n_img[0]])
    p_px = camera.to_px(point)
    reach = 4.0 * (camera.width + camera.height)  # well past the image edges
    front, back = p_px - (band - 0.5) * n_img, p_px - (depth - band + 0.5) * n_img
    quad = np.array([front + reach * t_img, front - reach * t_img, back - reach * t_img, back + reach * t_img])
    cv2.fillPoly(img, [_fixed(quad)], style.tissue_bgr, cv2.LINE_8, SHIFT)
    bands = [_line_band(p_px, n_img, img.shape[:2], band), _line_band(p_px - depth * n_img, n_img, img.shape[:2], band)]
    ys = np.concatenate([b[0] for b in bands])
    xs = np.concatenate([b[1] for b in bands])
    sd = (xs - p_px[0]) * n_img[0] + (ys - p_px[1]) * n_img[1]   # > 0 in front of the surface
    alpha = _inside(sd, sigma_e) * _inside(-depth - sd, sigma_e)
    _blend(img, ys, xs, alpha, np.asarray(style.tissue_bgr, float))
    return (float(p_px[0]), float(p_px[1])), (float(n_img[0]), float(n_img[1]))


def _line_band(p: np.ndarray, n: np.ndarray, shape: tuple[int, int], half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixel rows and columns within ``half_width`` px (at least) of the line through ``p`` with unit normal ``n``."""
    h, w = shape
    along_u = abs(n[1]) >= abs(n[0])  # the line runs more along the columns than along the rows
    major = np.arange(w if along_u else h, dtype=float)
    nm, nn = (n[0], n[1]) if along_u else (n[1], n[0])
    pm, pn = (p[0], p[1]) if along_u else (p[1], p[0])
    centre = pn - (major - pm) * nm / nn
    k = int(math.ceil(half_width / abs(nn))) + 1
    minor = np.round(centre)[:, None] + np.arange(-k, k + 1)[None, :]
    mj = np.broadcast_to(major[:, None], minor.shape)
    ok = (minor >= 0) & (minor <= (h - 1 if along_u else w - 1))
    mj, minor = mj[ok].astype(np.intp), minor[ok].astype(np.intp)
    return (minor, mj) if along_u else (mj, minor)


@functools.lru_cache(maxsize=8)
def _background(camera: CameraConfig, style: RenderStyle) -> np.ndarray:
    """The static back of the scene: a lit, vignetted background. Read-only, cached."""
    h, w = camera.height, camera.width
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
    gain = 1.0 - camera.vignetting * r2
    img = (gain[..., None] * np.array(style.background_bgr, np.float32)).round().astype(np.uint8)
    img.setflags(write=False)
    return img


def _draw_sheath(img: np.ndarray, camera: CameraConfig, style: RenderStyle, sigma_e: float) -> None:
    """The sheath along -x up to the base point, in front of the part of the body inside it."""
    h, w = img.shape[:2]
    u0, v0 = camera.base_px
    r = 0.5 * style.sheath_diameter / camera.metres_per_px
    reach = _reach(sigma_e)
    y0, y1 = max(int(math.floor(v0 - r - reach)), 0), min(int(math.ceil(v0 + r + reach)), h - 1)
    x1 = min(int(math.ceil(u0 + reach)), w - 1)
    if y1 < y0 or x1 < 0:
        return
    ys, xs = np.mgrid[y0:y1 + 1, 0:x1 + 1]
    ys, xs = ys.ravel(), xs.ravel()
    alpha = _inside(np.abs(ys - v0) - r, sigma_e) * _inside(xs - u0, sigma_e)
    _blend(img, ys, xs, alpha, np.asarray(style.sheath_bgr, float))


# -- sensor noise --------------------------------------------------------------------------

# The noise is applied with saturating uint8 arithmetic only (OpenCV's fastest path, ~4x
# quicker than float or mixed int16): a unit-normal sample z is stored as its positive and
# negative parts (× _UNIT_ONE) and the per-pixel σ as σ × _SIGMA_ONE, so that
# img + z σ = img + pos·σ' / 256 - neg·σ' / 256, each product rounded to whole DN.
_UNIT_ONE = 32
_SIGMA_ONE = 8


@functools.lru_cache(maxsize=4)
def _noise_bank(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative parts of unit-normal samples (× _UNIT_ONE, uint8), a margin larger
    than the image on each axis."""
    z = np.random.default_rng(20140101).standard_normal((height + _NOISE_PAD, width + _NOISE_PAD, 3))
    z = np.clip(z, -255 / _UNIT_ONE, 255 / _UNIT_ONE)
    pos = np.round(np.maximum(z, 0.0) * _UNIT_ONE).astype(np.uint8)
    neg = np.round(np.maximum(-z, 0.0) * _UNIT_ONE).astype(np.uint8)
    pos.setflags(write=False)
    neg.setflags(write=False)
    return pos, neg


@functools.lru_cache(maxsize=8)
def _sigma_lut(read_noise_dn: float, electrons_per_dn: float) -> np.ndarray:
    """σ of the sensor noise for each 8-bit signal level, read noise ⊕ shot noise (DN × _SIGMA_ONE)."""
    level = np.arange(256, dtype=np.float64)
    sigma = np.sqrt(read_noise_dn**2 + level / electrons_per_dn)
    return np.clip(np.round(sigma * _SIGMA_ONE), 0, 255).astype(np.uint8).reshape(1, 256)


def _add_sensor_noise(img: np.ndarray, camera: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    dy, dx = (int(k) for k in rng.integers(0, _NOISE_PAD + 1, size=2))  # one of ~9400 crops
    pos, neg = (part[dy:dy + h, dx:dx + w] for part in _noise_bank(h, w))
    sigma = cv2.LUT(img, _sigma_lut(camera.read_noise_dn, camera.electrons_per_dn))
    scale = 1.0 / (_UNIT_ONE * _SIGMA_ONE)
    up = cv2.multiply(pos, sigma, scale=scale)
    down = cv2.multiply(neg, sigma, scale=scale)
    return cv2.subtract(cv2.add(img, up), down)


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


__all__ = ["DEFAULT_STYLE", "FrameTruth", "MARKER_NAMES", "RenderStyle", "render_frame"]
