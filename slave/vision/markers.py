"""Tip pose from the two red markers on the rigid ablation tip (thesis §6.2, Fig. 6.5).

The red component of the frame is turned into a binary image, its connected regions are the
marker candidates, and the tip pose follows from the centroids of the proximal and distal
marker. Centroids are weighted by the red score so that anti-aliased edges count in
proportion and the estimate is sub-pixel.

To never report a wrong pose, a candidate only counts as a marker when it is saturated red
(tissue pink, however red its flecks, has green and blue well above half its red) and sits on
the dark catheter (dark pixels in a ring around it); a red region with no dark pixel near it is
not even measured, so tissue in view costs next to nothing. More candidates than can be told
apart give no pose: ``track_markers`` returns None and ``track_markers_detailed`` says why.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np

from slave.vision.image import PixelFrame, check_bgr, redness, weighted_centroid


def marker_score(image_bgr: np.ndarray) -> np.ndarray:
    """Saturated-red score per pixel, uint8: R - max(G, B) where max(G, B) <= MAX_GB_SHARE·R, else 0."""
    b, g, r = cv2.split(image_bgr)
    gb = cv2.max(g, b)
    saturated = cv2.compare(gb, cv2.multiply(r, MAX_GB_SHARE, dtype=cv2.CV_8U), cv2.CMP_LE)
    return cv2.bitwise_and(cv2.subtract(r, gb), saturated)

RED_THRESHOLD = 60
"""Red score (R - max(G, B), 0-255) above which a pixel belongs to a marker candidate."""
MAX_GB_SHARE = 0.45
"""A marker pixel's green and blue stay below this share of its red: the markers are saturated
red, where tissue pink (R high, G and B well above half of it) is not, however red its
texture, so pink areas never become candidates."""
WEIGHT_FLOOR = 12
"""Red score below which a pixel adds no weight to a centroid (camera noise)."""
MIN_DARK_FRACTION = 0.08
"""Share of dark pixels in the ring around a candidate for it to count as on the catheter."""
MIN_SEPARATION_PX = 3.0
"""Closer centroids give no usable tip angle."""
DARK_SHARE = 0.6
"""A pixel whose brightest channel is below this share of the frame's bright level (90th
percentile) is catheter: dark in every channel, where a deep tissue pink is bright in red."""
NEAR_DARK_STEPS = 3
"""A candidate must have a dark pixel within this many detection steps of its coarse region."""
DETECT_STEP = 4
"""Pixel step of the detection pass: marker discs must be at least ~2 steps (8 px) across
(a 7-Fr disc is ~12 px at the bench's 0.2 mm/px); they are measured at full resolution."""


class LossReason(str, Enum):
    """Why no pose was reported."""

    NO_MARKERS = "no_markers"          # no red region at all (also: channels swapped, blank frame)
    ONE_MARKER = "one_marker"          # only one marker on the catheter: the other is occluded or out of view
    OFF_CATHETER = "off_catheter"      # red regions near the catheter exist but none sits on it
    AMBIGUOUS = "ambiguous"            # more red regions on the catheter than can be told apart
    TOO_CLOSE = "too_close"            # the two centroids nearly coincide: no angle


@dataclass(frozen=True)
class MarkerCandidate:
    """One red region: weighted centroid (px), area (px), whether it sits on the catheter."""

    u: float
    v: float
    area: int
    on_catheter: bool


@dataclass(frozen=True)
class MarkerTrack:
    """Outcome of one frame. ``reason`` is None exactly when a pose was found."""

    reason: LossReason | None
    candidates: tuple[MarkerCandidate, ...] = ()
    proximal_px: tuple[float, float] | None = None
    distal_px: tuple[float, float] | None = None
    proximal_mm: tuple[float, float] | None = None
    distal_mm: tuple[float, float] | None = None
    angle_deg: float | None = None

    @property
    def ok(self) -> bool:
        return self.reason is None

    def tip_pose(self, tip_length: float, distal_offset: float) -> np.ndarray | None:
        """Distal end of the rigid tip [x, y, φ] (m, m, rad, base frame), or None when a marker
        is lost: the distal marker moved along the marker direction by the rest of the rigid tip
        (``tip_length`` m long, the distal marker ``distal_offset`` m from its proximal end)."""
        if self.reason is not None:
            return None
        phi = math.radians(self.angle_deg)
        d = np.asarray(self.distal_mm, dtype=float) * 1e-3
        return np.array([*(d + (tip_length - distal_offset) * np.array([math.cos(phi), math.sin(phi)])), phi])

    def as_dict(self) -> dict | None:
        """The public-API result (docs/architecture.md) of ``track_markers``, or None when a marker is lost."""
        if self.reason is not None:
            return None
        return {"proximal_mm": list(self.proximal_mm), "distal_mm": list(self.distal_mm),
                "angle_deg": self.angle_deg}


def _candidates(image: np.ndarray, min_area_px: int) -> list[MarkerCandidate]:
    """Red regions: found on a copy sampled every ``DETECT_STEP`` pixels (16× fewer pixels to
    label), then measured at full resolution inside each region's box."""
    h, w = image.shape[:2]
    k = DETECT_STEP
    small = cv2.resize(image, (w // k, h // k), interpolation=cv2.INTER_NEAREST)
    _, mask = cv2.threshold(marker_score(small), RED_THRESHOLD - 1, 255, cv2.THRESH_BINARY)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    found: list[MarkerCandidate] = []
    if n < 2:
        return found
    # a marker sits on the dark catheter: a region with no dark pixel near it on the coarse
    # copy (a red fleck on the tissue or the background) is not worth measuring
    value = _value(small)
    dark = cv2.erode(value, np.ones((2 * NEAR_DARK_STEPS + 1,) * 2, np.uint8))   # local minimum
    dark_level = DARK_SHARE * float(np.percentile(value[::4, ::4], 90))  # a sparse sample suffices
    for i in range(1, n):
        sx, sy, sw, sh = (int(c) for c in stats[i][:4])
        if int(dark[sy:sy + sh, sx:sx + sw].min()) >= dark_level:
            continue
        x, y, bw, bh = k * sx, k * sy, k * sw, k * sh
        pad = max(6, (bw + bh) // 4)
        u0, v0 = max(x - pad, 0), max(y - pad, 0)
        u1, v1 = min(x + bw + pad, w), min(y + bh + pad, h)
        cand = _measure(image[v0:v1, u0:u1], (x + bw / 2 - u0, y + bh / 2 - v0), pad, min_area_px)
        if cand is not None:
            found.append(MarkerCandidate(cand[0] + u0, cand[1] + v0, cand[2], cand[3]))
    return found


def _measure(patch: np.ndarray, centre: tuple[float, float], pad: int,
             min_area_px: int) -> tuple[float, float, int, bool] | None:
    """Weighted centroid (patch px), area and on-catheter test of the red region nearest ``centre``."""
    _, mask = cv2.threshold(marker_score(patch), RED_THRESHOLD - 1, 255, cv2.THRESH_BINARY)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n < 2:
        return None
    i = 1 + int(np.argmin(np.hypot(cents[1:, 0] - centre[0], cents[1:, 1] - centre[1])))
    area = int(stats[i][4])
    if area < min_area_px:
        return None
    own = (labels == i).astype(np.uint8)
    near = cv2.dilate(own, np.ones((5, 5), np.uint8))          # the region and its anti-aliased rim
    ring = _ring(own, near, pad)
    red = redness(patch)
    # weights: the plain red score (the rim over the light background is less saturated than
    # the disc; cutting it would bias the centroid), above what the surroundings score (a pink
    # tissue next to the marker would pull the centroid toward it)
    floor = max(WEIGHT_FLOOR, int(np.percentile(red[ring], 90)) if ring.any() else 0)
    c = weighted_centroid(cv2.subtract(red, floor) * near)
    if c is None:
        return None
    return c[0], c[1], area, _on_catheter(patch, ring)


def _value(image_bgr: np.ndarray) -> np.ndarray:
    """max(B, G, R) per pixel: dark in every channel is the catheter; a deep pink is not."""
    b, g, r = cv2.split(image_bgr)
    return cv2.max(cv2.max(b, g), r)


def _ring(own: np.ndarray, near: np.ndarray, pad: int) -> np.ndarray:
    """Boolean ring just outside a region's rim ``near``, about ``pad``/2 px wide."""
    k = max(3, pad // 2) * 2 + 1
    outer = cv2.dilate(own, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    return (outer > 0) & (near == 0)


def _on_catheter(patch_bgr: np.ndarray, ring: np.ndarray) -> bool:
    """True when dark (catheter) pixels touch the region: the ring just outside it holds some."""
    if not ring.any():
        return False
    gray = _value(patch_bgr)[ring].astype(np.float32)
    bright = float(np.percentile(gray, 90))
    dark = gray < DARK_SHARE * bright
    return bright > 0 and float(dark.mean()) >= MIN_DARK_FRACTION


def _pick_pair(cands: list[MarkerCandidate], spacing_px: float | None,
               spacing_tol: float) -> tuple[MarkerCandidate, MarkerCandidate] | LossReason:
    on = [c for c in cands if c.on_catheter]
    if not cands:
        return LossReason.NO_MARKERS
    if not on:
        return LossReason.OFF_CATHETER
    if len(on) == 1:
        return LossReason.ONE_MARKER
    pairs = []
    for i in range(len(on)):
        for j in range(i + 1, len(on)):
            a, b = on[i], on[j]
            if spacing_px is not None:
                d = math.hypot(a.u - b.u, a.v - b.v)
                if abs(d - spacing_px) > spacing_tol * spacing_px:
                    continue
            # markers are discs of one size: prefer big, equal regions
            score = min(a.area, b.area) / max(a.area, b.area) * (a.area + b.area)
            pairs.append((score, a, b))
    if not pairs:
        return LossReason.ONE_MARKER if spacing_px is not None else LossReason.AMBIGUOUS
    pairs.sort(key=lambda p: p[0], reverse=True)
    if len(pairs) > 1 and pairs[1][0] > 0.5 * pairs[0][0]:
        return LossReason.AMBIGUOUS
    return pairs[0][1], pairs[0][2]


FREE_END_PROBES = (0.6, 0.8, 1.0)
"""Distances (in marker spacings) beyond each marker at which the catheter is looked for."""


def _proximal_first(image: np.ndarray, pair: tuple[MarkerCandidate, MarkerCandidate],
                    base_px: tuple[float, float]) -> tuple[MarkerCandidate, MarkerCandidate]:
    """Order the pair (proximal, distal). The catheter goes on beyond the proximal marker (the
    flexing section) but soon ends beyond the distal one (the free end of the rigid tip), so
    the side of the marker axis that stays dark is the proximal side. Where that cannot be told
    (both sides dark or light), the marker nearer the base point is taken as proximal, which
    holds for bends below 180°."""
    a, b = pair
    h, w = image.shape[:2]
    du, dv = b.u - a.u, b.v - a.v
    sample = cv2.cvtColor(image[::16, ::16], cv2.COLOR_BGR2GRAY)
    dark_level = 0.6 * float(np.percentile(sample, 90))

    def dark_beyond(c: MarkerCandidate, sign: float) -> int:
        hits = 0
        for t in FREE_END_PROBES:
            u, v = int(round(c.u + sign * t * du)), int(round(c.v + sign * t * dv))
            if 0 <= u < w and 0 <= v < h:
                hits += int(float(image[v, u].mean()) < dark_level)
        return hits

    beyond_a, beyond_b = dark_beyond(a, -1.0), dark_beyond(b, +1.0)
    if beyond_a > beyond_b:
        return a, b
    if beyond_b > beyond_a:
        return b, a
    u0, v0 = base_px
    near, far = sorted(pair, key=lambda c: math.hypot(c.u - u0, c.v - v0))
    return near, far


def track_markers_detailed(image_bgr: np.ndarray, mm_per_px: float, base_px: tuple[float, float], *,
                           spacing_mm: float | None = None, spacing_tol: float = 0.3,
                           min_area_px: int = 6) -> MarkerTrack:
    """Find the proximal and distal marker; the result says why when it cannot.

    ``spacing_mm`` (optional, known from the catheter) rejects red regions whose distance does
    not match the marker spacing within ``spacing_tol`` (relative). The proximal marker is the
    one nearer the base point (true for bends below 180°). ``angle_deg`` is the direction from
    the proximal to the distal marker, counter-clockwise from +x.
    """
    image = check_bgr(image_bgr)
    frame = PixelFrame.checked(mm_per_px, base_px)
    if spacing_mm is not None and not (math.isfinite(spacing_mm) and spacing_mm > 0):
        raise ValueError(f"spacing_mm must be finite and > 0, got {spacing_mm!r}")
    if not (0.0 < spacing_tol < 1.0):
        raise ValueError(f"spacing_tol must be in (0, 1), got {spacing_tol!r}")
    cands = _candidates(image, int(min_area_px))
    spacing_px = None if spacing_mm is None else spacing_mm / frame.mm_per_px
    picked = _pick_pair(cands, spacing_px, spacing_tol)
    if isinstance(picked, LossReason):
        return MarkerTrack(picked, tuple(cands))
    a, b = _proximal_first(image, picked, frame.base_px)
    if math.hypot(a.u - b.u, a.v - b.v) < MIN_SEPARATION_PX:
        return MarkerTrack(LossReason.TOO_CLOSE, tuple(cands))
    xa, ya = frame.to_mm(a.u, a.v)
    xb, yb = frame.to_mm(b.u, b.v)
    angle = math.degrees(math.atan2(float(yb - ya), float(xb - xa)))
    return MarkerTrack(None, tuple(cands), (a.u, a.v), (b.u, b.v),
                       (float(xa), float(ya)), (float(xb), float(yb)), angle)


def track_markers(image_bgr: np.ndarray, mm_per_px: float, base_px: tuple[float, float]) -> dict | None:
    """Tip markers in the base frame (public API, docs/architecture.md).

    Returns ``{"proximal_mm": [x, y], "distal_mm": [x, y], "angle_deg": a}`` (mm, degrees,
    counter-clockwise from +x), or None when a marker is lost. Bad arguments raise ValueError.
    Use ``track_markers_detailed`` for the loss reason.
    """
    return track_markers_detailed(image_bgr, mm_per_px, base_px).as_dict()
