"""Catheter centerline, arc length and curvature from one camera frame (thesis §5.2.2, §5.3).

Two methods share the front end (base point from the green disc, catheter weight image) and
the back end (moving-average smoothing, parametric smoothing spline, arc length by eq 5.1,
tangent angle at 0.5 mm spacing and curvature by eq 5.2):

``"algorithm1"`` — Algorithm 1 of the thesis: a 5-px wide vertical window moves along the
    image in 5-px steps and the centroid of the catheter pixels inside it is a centerline
    point; once two successive centroids are more than 10 px apart (the tip is steeper than
    ~60°, heading for 90°) the window turns horizontal and moves vertically. Beyond the
    thesis it also turns back to vertical when the catheter heads backward (past ~120°), so
    hooked shapes are followed too.
``"trace"`` — tube tracing: from the base point, step along the current tangent and re-centre
    on the catheter across a profile perpendicular to it. It needs no switching rule, so it
    follows any bend (curls past 180°) and keeps the window square to the catheter, which
    is where Algorithm 1's windows cut it obliquely.

Which is better where (``python bench/vision.py --accuracy``, tests/test_vision_centerline.py
and tests/test_vision_simframes.py): on the bench's shapes (tip angle up to ~140°) both follow
the true axis within 0.1-0.3 px RMS and give the mid-section curvature within a few percent;
tracing is somewhat more accurate near the marker discs and at steep sections (its profile
stays square to the catheter, Algorithm 1's windows cut it obliquely before they turn) and is
the one that follows curls past 180° reliably; Algorithm 1 is the thesis' method, slightly
faster, and the default.

Centroids are weighted by a soft catheter mask (darkness scaled between the background and
catheter grey levels) rather than the plain binary image, which makes them sub-pixel.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.interpolate import splev, splprep

from slave.vision.image import PixelFrame, check_bgr, colourfulness, greenness, weighted_centroid

WINDOW_PX = 5
"""Width of the moving window and its step (Algorithm 1)."""
SWITCH_DISTANCE_PX = 10.0
END_MASS_FRACTION = 0.85
"""A window holding less catheter than this share of the previous ones (their lower quartile,
so that marker discs do not count) has reached the tip end."""
"""Centroid-to-centroid distance that turns the window (Algorithm 1, line 22)."""
SAMPLE_SPACING_MM = 0.5
"""Spacing of the tangent-angle samples for eq 5.2."""
COLOUR_THRESHOLD = 60
"""Channel spread (or green score) above which a pixel is a red marker or the green base disc,
counted as part of the catheter's silhouette."""
BASE_SEARCH_PX = 40
"""The green base disc is looked for this far around the calibrated base pixel."""
METHODS = ("algorithm1", "trace")
ROI_STRIDE_PX = 4
"""Subsampling of the view that finds the region of dark pixels (the catheter's bounding box)."""
ROI_MARGIN_PX = 32
"""Margin around that box within which the weights are computed (beyond the windows' reach)."""
SMOOTHING_PX = 0.15
"""Expected scatter of centroids about the true line (px): sets the spline's smoothing."""


class CenterlineNotFound(ValueError):
    """The frame shows no catheter leaving the base point."""


@dataclass(frozen=True)
class Centerline:
    """The extracted shape, sampled every ``SAMPLE_SPACING_MM`` of arc length from the base.

    Base frame, mm: x along the sheath, y toward the bending side; ``angle_rad`` is the
    tangent angle (counter-clockwise from +x), ``curvature_per_mm`` = d(angle)/ds (eq 5.2).
    """

    s_mm: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    angle_rad: np.ndarray
    curvature_per_mm: np.ndarray
    method: str
    base_found_px: tuple[float, float]
    """Base point used: the green disc's centroid, or the calibrated pixel when no disc shows."""
    points_px: np.ndarray = field(repr=False)
    """Raw centroid points (u, v) found by the method, before smoothing."""

    @property
    def length_mm(self) -> float:
        return float(self.s_mm[-1])

    def point_at(self, distance_mm: float | np.ndarray) -> np.ndarray:
        """Point(s) [x, y] (mm) at arc length ``distance_mm`` from the base (eq 5.1)."""
        d = np.asarray(distance_mm, dtype=float)
        if np.any(~np.isfinite(d)) or np.any(d < 0) or np.any(d > self.s_mm[-1]):
            raise ValueError(f"distance_mm must lie in [0, {self.s_mm[-1]:.2f}] mm, got {distance_mm!r}")
        return np.stack([np.interp(d, self.s_mm, self.x_mm), np.interp(d, self.s_mm, self.y_mm)], axis=-1)

    def curvature_at(self, distance_mm: float | np.ndarray) -> np.ndarray:
        """Curvature (1/mm) at arc length ``distance_mm`` (linear interpolation)."""
        return np.interp(np.asarray(distance_mm, dtype=float), self.s_mm, self.curvature_per_mm)

    def as_dict(self) -> dict:
        """The public-API result (docs/architecture.md) of ``extract_centerline`` plus the tangent angle (deg)."""
        return {"s_mm": self.s_mm.tolist(), "x_mm": self.x_mm.tolist(), "y_mm": self.y_mm.tolist(),
                "curvature_per_mm": self.curvature_per_mm.tolist(),
                "angle_deg": np.degrees(self.angle_rad).tolist(), "method": self.method}


# ---------------------------------------------------------------- front end: base point and mask

def find_base_point(image: np.ndarray, frame: PixelFrame) -> tuple[float, float]:
    """Centroid of the green base disc near the calibrated base pixel (Algorithm 1, lines 3-9);
    the calibrated pixel itself when no disc is visible."""
    h, w = image.shape[:2]
    u0, v0 = frame.base_px
    x0, x1 = int(max(u0 - BASE_SEARCH_PX, 0)), int(min(u0 + BASE_SEARCH_PX + 1, w))
    y0, y1 = int(max(v0 - BASE_SEARCH_PX, 0)), int(min(v0 + BASE_SEARCH_PX + 1, h))
    if x1 - x0 < 3 or y1 - y0 < 3:
        return frame.base_px
    green = greenness(image[y0:y1, x0:x1])
    if int(green.max()) < COLOUR_THRESHOLD:
        return frame.base_px
    weights = cv2.subtract(green, 12)
    weights[green < COLOUR_THRESHOLD // 2] = 0
    c = weighted_centroid(weights, x0, y0)
    return frame.base_px if c is None else c


def catheter_weights(image: np.ndarray, base: tuple[float, float]) -> np.ndarray:
    """Soft catheter mask in [0, 1] (float32), see ``catheter_weights_roi``."""
    return catheter_weights_roi(image, base)[0]


def catheter_weights_roi(image: np.ndarray, base: tuple[float, float]) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """Soft catheter mask in [0, 1] (float32): 1 on the dark catheter and the discs on it,
    0 on the light background, in between on anti-aliased edges (Algorithm 1, lines 10-11).

    The background grey level is the image's median (the background fills most of the view);
    the catheter's is read where it leaves the base point (darkest tenth of a patch there),
    which stays right when the catheter is a thin sliver of the image and the background is
    uneven, where a global threshold (Otsu) splits the background instead.

    Also returns the region (x0, y0, x1, y1), half-open pixel bounds, outside which the
    weights are 0.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h, w = gray.shape
    u0, v0 = int(round(base[0])), int(round(base[1]))
    patch = gray[max(v0 - 4 * WINDOW_PX, 0):max(v0 + 4 * WINDOW_PX, 0), max(u0 + 2, 0):max(u0 + 6 * WINDOW_PX, 0)]
    if patch.size < 20:
        raise CenterlineNotFound("base point too close to the image edge")
    fg = float(np.percentile(patch, 10))
    small = gray[::ROI_STRIDE_PX, ::ROI_STRIDE_PX]
    bg = float(np.median(small))
    if bg - fg < 40.0:
        raise CenterlineNotFound(f"no dark catheter at the base point (grey {fg:.0f} vs background {bg:.0f})")
    # Only the region around the dark pixels is converted (a subsampled view finds it):
    # beyond it the weights are 0, as the background is there anyway.
    rows, cols = np.nonzero(small < 0.5 * (bg + fg))
    y0 = max(min(int(rows.min()) * ROI_STRIDE_PX if rows.size else v0, v0 - BASE_SEARCH_PX) - ROI_MARGIN_PX, 0)
    y1 = min(max(int(rows.max()) * ROI_STRIDE_PX if rows.size else v0, v0 + BASE_SEARCH_PX) + ROI_MARGIN_PX + 1, h)
    x0 = max(min(int(cols.min()) * ROI_STRIDE_PX if cols.size else u0, u0 - BASE_SEARCH_PX) - ROI_MARGIN_PX, 0)
    x1 = min(max(int(cols.max()) * ROI_STRIDE_PX if cols.size else u0, u0 + BASE_SEARCH_PX) + ROI_MARGIN_PX + 1, w)
    levels = np.arange(256, dtype=np.float32)
    darkness = np.clip((bg - levels) / (bg - fg), 0.0, 1.0).astype(np.float32)
    wts = np.zeros((h, w), np.float32)
    wts[y0:y1, x0:x1] = cv2.LUT(gray[y0:y1, x0:x1], darkness)
    roi = (x0, y0, x1, y1)
    # Saturated discs sit on the catheter and count as catheter. The red ones are dark enough
    # already; the green base disc is not, and lies within BASE_SEARCH_PX of the base point.
    y0, y1 = max(v0 - BASE_SEARCH_PX, 0), min(v0 + BASE_SEARCH_PX + 1, h)
    x0, x1 = max(u0 - BASE_SEARCH_PX, 0), min(u0 + BASE_SEARCH_PX + 1, w)
    if y1 > y0 and x1 > x0:
        disc = cv2.LUT(colourfulness(image[y0:y1, x0:x1]), (levels >= COLOUR_THRESHOLD).astype(np.float32))
        wts[y0:y1, x0:x1] = cv2.max(wts[y0:y1, x0:x1], disc)
    return wts, roi


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges [a, b) of consecutive True values."""
    d = np.diff(np.concatenate(([0], mask.view(np.int8), [0])))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), ends.tolist()))


_ACROSS = np.arange(WINDOW_PX, dtype=np.float32)


class StripProfiles:
    """Algorithm 1's window sums for a whole frame at once, so that each window costs a few
    look-ups instead of a few small array operations.

    Over the region where the weights are not 0, the strips of one grid (centres one window
    apart; vertical strips are WINDOW_PX columns, horizontal ones WINDOW_PX rows) are
    reduced across in a few whole-array operations — the catheter weight summed across the strip,
    its first moment about the centre, the count of pixels above one half — and turned into
    prefix sums along the strip, from which any run's total, centroid and area follow by
    differences."""

    def __init__(self, w: np.ndarray, roi: tuple[int, int, int, int] | None = None) -> None:
        self.w = w
        self.roi = (0, 0, w.shape[1], w.shape[0]) if roi is None else roi
        """(x0, y0, x1, y1): the weights are 0 outside."""
        x0, y0, x1, y1 = self.roi
        self._region = w[y0:y1, x0:x1]
        self._grids: dict[tuple[bool, int], tuple[np.ndarray, ...]] = {}

    def _grid(self, vertical: bool, phase: int) -> tuple[np.ndarray, ...]:
        grid = self._grids.get((vertical, phase))
        if grid is None:
            r = self._region if vertical else self._region.T          # rows: along the strips
            n = (r.shape[1] - phase) // WINDOW_PX
            slab = np.ascontiguousarray(r[:, phase:phase + n * WINDOW_PX]).reshape(r.shape[0] * n, WINDOW_PX)
            # column by column (no BLAS call: its threads cost more than they save here)
            cols = [slab[:, j] for j in range(WINDOW_PX)]
            above = slab > 0.5
            total = np.add.reduce(cols, dtype=np.float64).reshape(r.shape[0], n)
            moment = sum((j - WINDOW_PX // 2) * c for j, c in enumerate(cols) if j != WINDOW_PX // 2)
            count = np.add.reduce([above[:, j] for j in range(WINDOW_PX)], dtype=np.int16).reshape(r.shape[0], n)
            along = np.arange(r.shape[0], dtype=np.float64)[:, None]

            def prefix(a):
                out = np.zeros((n, r.shape[0] + 1))
                np.cumsum(a.T, axis=1, out=out[:, 1:])
                return out

            grid = (np.ascontiguousarray((count > 0).T), prefix(total), prefix(total * along),
                    prefix(moment.reshape(r.shape[0], n).astype(np.float64)), prefix(count.astype(np.float64)))
            self._grids[(vertical, phase)] = grid
        return grid

    def centroid(self, vertical: bool, centre: int, predicted: float,
                 gate: float) -> tuple[tuple[float, float], float] | None:
        """Centroid (u, v) of the catheter pixels in the strip at ``centre`` (vertical: columns
        around it; horizontal: rows), taking the run of catheter pixels nearest ``predicted``
        (the coordinate along the strip) within ``gate`` px. Also returns the run's catheter
        area (pixels above one half), which drops where the window only partly covers the
        catheter."""
        h, width = self.w.shape
        half = WINDOW_PX // 2
        limit, along_size = (width, h) if vertical else (h, width)
        if centre - half < 0 or centre + half >= limit:
            return None
        lo_p = int(max(math.floor(predicted - gate), 0))
        hi_p = int(min(math.ceil(predicted + gate) + 1, along_size))
        if hi_p - lo_p < 2:
            return None
        x0, y0, x1, y1 = self.roi
        across0, across1, offset, end = (x0, x1, y0, y1) if vertical else (y0, y1, x0, x1)
        if not across0 <= centre < across1:
            return None                                    # outside the region: no catheter there
        c = centre - half - across0                        # the strip's first column (row) in the region
        if c < 0:
            return None
        support_all, p_total, p_along, p_moment, p_count = self._grid(vertical, c % WINDOW_PX)
        k = c // WINDOW_PX
        if k >= support_all.shape[0]:
            return None
        lo, hi = max(lo_p, offset) - offset, min(hi_p, end) - offset    # region coordinates
        if hi - lo < 1:
            return None
        support = support_all[k, lo:hi]
        idx = np.flatnonzero(support)
        if idx.size == 0:
            return None
        if idx[-1] - idx[0] + 1 == idx.size:               # one run (the usual case): no run search
            a, b = int(idx[0]), int(idx[-1]) + 1
        else:
            runs = _runs(support)
            mids = [lo + offset + 0.5 * (r0 + r1 - 1) for r0, r1 in runs]
            a, b = runs[int(np.argmin([abs(m - predicted) for m in mids]))]
        # anti-aliased rims, within the gate (the weights are 0 beyond the region)
        a, b = lo + max(a - 2, lo_p - offset - lo), lo + min(b + 2, hi_p - offset - lo)
        a, b = max(a, 0), min(b, p_total.shape[1] - 1)
        total = p_total[k, b] - p_total[k, a]
        if total <= 0.0:
            return None
        along = offset + (p_along[k, b] - p_along[k, a]) / total
        across = centre + (p_moment[k, b] - p_moment[k, a]) / total
        return ((across, along) if vertical else (along, across)), float(p_count[k, b] - p_count[k, a])


def _catheter_width_px(w: np.ndarray, base: tuple[float, float]) -> float:
    """Apparent catheter width (px) just beyond the base point, from a vertical strip."""
    u = int(round(base[0])) + 3 * WINDOW_PX
    if u >= w.shape[1]:
        raise CenterlineNotFound("base point at the image edge")
    col = w[:, max(u - 2, 0):u + 3].mean(axis=1)
    runs = _runs(col > 0.5)
    if not runs:
        raise CenterlineNotFound("no catheter pixels beyond the base point")
    a, b = min(runs, key=lambda r: abs(0.5 * (r[0] + r[1]) - base[1]))
    if abs(0.5 * (a + b) - base[1]) > max(b - a, 10):
        raise CenterlineNotFound("no catheter pixels at the base point")
    flank = np.concatenate((col[max(a - 2 * (b - a) - 2, 0):max(a - 2, 0)], col[b + 2:b + 2 * (b - a) + 2]))
    if flank.size == 0 or float(flank.mean()) > 0.25:
        raise CenterlineNotFound("no clear catheter at the base point (cluttered or noisy frame)")
    return float(col[max(a - 2, 0):b + 2].sum())


# ---------------------------------------------------------------- method 1: Algorithm 1

def algorithm1_points(w: np.ndarray, base: tuple[float, float], width_px: float,
                      roi: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Centroid points (u, v) from the base to the tip end by Algorithm 1's moving window;
    ``roi`` (x0, y0, x1, y1): where ``w`` is not 0 (default: everywhere)."""
    # plain floats in the loop: it runs once per window, where numpy's per-call cost dominates
    pts: list[tuple[float, float]] = [(float(base[0]), float(base[1]))]
    vertical, direction = True, 1          # start: vertical window moving toward +u (+x)
    gate = max(1.5 * width_px, 8.0)
    centre = int(round(base[0])) + WINDOW_PX
    turned = False
    masses: list[float] = []
    strips = StripProfiles(w, roi)
    for _ in range(4 * (w.shape[0] + w.shape[1])):          # a path cannot be longer than this
        pu, pv = pts[-1]
        su, sv = (pu - pts[-2][0], pv - pts[-2][1]) if len(pts) > 1 else (1.0, 0.0)
        if vertical:
            predicted = pv + (sv / su * (centre - pu) if abs(su) > 1e-9 else 0.0)
        else:
            predicted = pu + (su / sv * (centre - pv) if abs(sv) > 1e-9 else 0.0)
        found = strips.centroid(vertical, centre, predicted, gate + WINDOW_PX)
        if found is None:
            break
        (nu, nv), mass = found
        du, dv = nu - pu, nv - pv
        jump = math.hypot(du, dv)
        if len(masses) >= 3 and jump <= SWITCH_DISTANCE_PX:
            recent = sorted(masses[-8:])
            if mass < END_MASS_FRACTION * recent[len(recent) // 4]:
                break                     # the window only partly covers the catheter: its end
        if jump > SWITCH_DISTANCE_PX and len(pts) > 1:
            masses.clear()                # a turned window cuts the catheter differently
            if turned:                    # turning again without a point found: the catheter ends
                break
            turned = True
            # window cuts the catheter too obliquely: turn it (line 22), heading where the catheter goes
            vertical = not vertical
            direction = 1 if (du if vertical else dv) > 0 else -1
            centre = int(round(pu if vertical else pv)) + direction * WINDOW_PX
            continue
        pts.append((nu, nv))
        masses.append(mass)
        turned = False
        centre += direction * WINDOW_PX
    return np.asarray(pts, dtype=float)


# ---------------------------------------------------------------- method 2: tube tracing

TRACE_STEP_PX = 4.0


def trace_points(w: np.ndarray, base: tuple[float, float], width_px: float) -> np.ndarray:
    """Centroid points (u, v) by stepping along the tangent and re-centring across the catheter."""
    h, width = w.shape
    half = 1.5 * width_px + 3.0
    offsets = np.arange(-half, half + 0.25, 0.5, dtype=np.float32)
    p = np.asarray(base, dtype=float)
    t = np.array([1.0, 0.0])
    pts = [p]
    for _ in range(int(4 * (h + width) / TRACE_STEP_PX)):
        q = p + TRACE_STEP_PX * t
        n = np.array([-t[1], t[0]])
        mu = (q[0] + offsets * n[0]).astype(np.float32)[None, :]
        mv = (q[1] + offsets * n[1]).astype(np.float32)[None, :]
        prof = cv2.remap(w, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)[0]
        runs = _runs(prof > 0.5)
        if not runs:
            break
        centre_idx = len(offsets) // 2
        a, b = min(runs, key=lambda r: abs(0.5 * (r[0] + r[1] - 1) - centre_idx))
        a, b = max(a - 4, 0), min(b + 4, len(prof))
        sub = prof[a:b]
        shift = float((sub * offsets[a:b]).sum() / sub.sum())
        if abs(shift) > width_px:
            break
        q = q + shift * n
        if not (0 <= q[0] < width and 0 <= q[1] < h):
            break
        t_new = (q - p) / np.hypot(*(q - p))
        p, t = q, t_new
        pts.append(q)
    return np.asarray(pts)


# ---------------------------------------------------------------- back end

def _tip_end(w: np.ndarray, last: np.ndarray, tangent: np.ndarray, limit_px: float) -> np.ndarray | None:
    """Where the catheter silhouette ends beyond ``last`` along ``tangent`` (w falls below 0.5)."""
    steps = np.arange(0.0, limit_px, 0.25, dtype=np.float32)
    mu = (last[0] + steps * tangent[0]).astype(np.float32)[None, :]
    mv = (last[1] + steps * tangent[1]).astype(np.float32)[None, :]
    prof = cv2.remap(w, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)[0]
    below = np.flatnonzero(prof < 0.5)
    if below.size == 0 or below[0] == 0:
        return None
    i = int(below[0])
    f = (prof[i - 1] - 0.5) / max(prof[i - 1] - prof[i], 1e-6)   # linear interpolation of the crossing
    return last + float(steps[i - 1] + f * (steps[i] - steps[i - 1])) * tangent


def _end_line(pts: np.ndarray, n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Line through the last ``n`` points (the straight rigid tip): the last point projected on
    it and its unit direction of travel."""
    tail = pts[-n:]
    mean = tail.mean(axis=0)
    _, _, vt = np.linalg.svd(tail - mean)
    d = vt[0] if np.dot(vt[0], tail[-1] - tail[0]) >= 0 else -vt[0]
    return mean + np.dot(tail[-1] - mean, d) * d, d


def moving_average(points: np.ndarray, window: int = 3) -> np.ndarray:
    """Moving average of interior points (Algorithm 1, line 31); the two end points stay."""
    if len(points) <= window or window < 2:
        return points.copy()
    kernel = np.ones(window) / window
    out = points.copy()
    k = window // 2
    for j in range(2):
        out[k:len(points) - k, j] = np.convolve(points[:, j], kernel, mode="valid")
    return out


def curve_from_points(points_px: np.ndarray, frame: PixelFrame, method: str, base_found: tuple[float, float],
                      smoothing_px: float | None = None) -> Centerline:
    """Smoothing spline through the centroid points (line 32), resampled every 0.5 mm of arc
    length (eq 5.1) with tangent angle and curvature (eq 5.2). ``smoothing_px`` is the expected
    scatter of the centroids about the true line."""
    x, y = frame.to_mm(points_px[:, 0], points_px[:, 1])
    keep = np.concatenate(([True], np.hypot(np.diff(x), np.diff(y)) > 1e-6))
    x, y = x[keep], y[keep]
    if len(x) < 5:
        raise CenterlineNotFound("too few centerline points found")
    chord = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    sigma = (SMOOTHING_PX if smoothing_px is None else smoothing_px) * frame.mm_per_px
    tck, _ = splprep([x, y], u=chord, s=len(x) * sigma ** 2, k=3)
    fine = np.linspace(0.0, chord[-1], max(20 * len(x), 200))
    dx, dy = splev(fine, tck, der=1)
    speed = np.hypot(dx, dy)
    arc = np.concatenate(([0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(fine))))  # eq 5.1
    s = np.arange(0.0, arc[-1], SAMPLE_SPACING_MM)
    if arc[-1] - s[-1] > 1e-3 * SAMPLE_SPACING_MM:
        s = np.append(s, arc[-1])                 # keep the exact tip end
    param = np.interp(s, arc, fine)
    xs, ys = splev(param, tck)
    dxs, dys = splev(param, tck, der=1)
    phi = np.unwrap(np.arctan2(dys, dxs))
    kappa = np.gradient(phi, s) if len(s) > 1 else np.zeros_like(s)      # eq 5.2
    return Centerline(s, np.asarray(xs), np.asarray(ys), phi, kappa, method, base_found, points_px)


def extract_centerline_detailed(image_bgr: np.ndarray, mm_per_px: float, base_px: tuple[float, float], *,
                                method: str = "algorithm1", smooth_window: int = 3) -> Centerline:
    """Extract the catheter centerline with ``method`` (``"algorithm1"`` or ``"trace"``).

    Raises CenterlineNotFound (a ValueError) when the frame shows no catheter at the base
    point, ValueError on bad arguments.
    """
    image = check_bgr(image_bgr)
    frame = PixelFrame.checked(mm_per_px, base_px)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    h, width = image.shape[:2]
    u0, v0 = frame.base_px
    if not (0 <= u0 < width and 0 <= v0 < h):
        raise ValueError(f"base_px {base_px!r} lies outside the {width}×{h} image")
    base = find_base_point(image, frame)
    w, roi = catheter_weights_roi(image, base)
    width_px = _catheter_width_px(w, base)
    pts = algorithm1_points(w, base, width_px, roi) if method == "algorithm1" else trace_points(w, base, width_px)
    if len(pts) < 4:
        raise CenterlineNotFound("the catheter could not be followed from the base point")
    last, tangent = _end_line(pts)
    end = _tip_end(w, last, tangent, 3.0 * WINDOW_PX + width_px)
    smoothed = moving_average(pts, smooth_window)
    if end is not None:
        smoothed = np.vstack([smoothed, end])
    return curve_from_points(smoothed, frame, method, (float(base[0]), float(base[1])))


def extract_centerline(image_bgr: np.ndarray, mm_per_px: float, base_px: tuple[float, float]) -> dict:
    """Centerline of the catheter in the base frame (public API, docs/architecture.md).

    Returns ``{"s_mm", "x_mm", "y_mm", "curvature_per_mm", "angle_deg", "method"}``: lists
    sampled every 0.5 mm of arc length from the base point (mm, 1/mm, degrees). Raises
    CenterlineNotFound (a ValueError) when no catheter leaves the base point.
    """
    return extract_centerline_detailed(image_bgr, mm_per_px, base_px).as_dict()
