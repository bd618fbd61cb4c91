"""Self-rendered test frames for the vision tests, independent of ``sim/render.py``.

A catheter of known shape (curvature profile of thesis §5.3: zero at the base, rising
linearly, constant over the mid-section, falling to zero, then the straight rigid ablation
tip) is drawn as an exact filled outline at 4× resolution and area-averaged down (so edges
are anti-aliased), then blurred and given Gaussian noise. Ground truth is analytic.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FLEX_MM = 65.0
RIGID_MM = 15.0
DIAMETER_MM = 2.33            # 7 Fr
MARKER_S_MM = (FLEX_MM + 3.0, FLEX_MM + 11.0)
MARKER_RADIUS_MM = 1.5
BASE_RADIUS_MM = 1.8
MM_PER_PX = 0.15
BASE_PX = (60.0, 400.0)
SIZE = (480, 640)


def curvature_profile(kappa0: float, ramp_in=(0.0, 20.0), ramp_out=(50.0, FLEX_MM)):
    """κ(s) (1/mm) for s in mm: 0 -> kappa0 linearly over ramp_in, constant, -> 0 over ramp_out, 0 on the rigid tip."""
    def kappa(s):
        s = np.asarray(s, dtype=float)
        up = np.clip((s - ramp_in[0]) / (ramp_in[1] - ramp_in[0]), 0.0, 1.0)
        down = np.clip((ramp_out[1] - s) / (ramp_out[1] - ramp_out[0]), 0.0, 1.0)
        return kappa0 * np.minimum(up, down)
    return kappa


@dataclass
class Truth:
    s_mm: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    phi: np.ndarray
    kappa: np.ndarray
    markers_mm: dict
    tip_angle_deg: float

    def at(self, s):
        return np.interp(s, self.s_mm, self.x_mm), np.interp(s, self.s_mm, self.y_mm)


def shape(kappa_fn, total_mm: float = FLEX_MM + RIGID_MM, start_angle: float = 0.0, ds: float = 0.005) -> Truth:
    """Integrate φ' = κ, x' = cos φ, y' = sin φ finely (trapezoid) from the base point."""
    s = np.arange(0.0, total_mm + ds / 2, ds)
    k = kappa_fn(s)
    phi = start_angle + np.concatenate(([0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * ds)))
    x = np.concatenate(([0.0], np.cumsum(0.5 * (np.cos(phi[1:]) + np.cos(phi[:-1])) * ds)))
    y = np.concatenate(([0.0], np.cumsum(0.5 * (np.sin(phi[1:]) + np.sin(phi[:-1])) * ds)))
    t = Truth(s, x, y, phi, k, {}, float(np.degrees(phi[-1])))
    t.markers_mm = {name: np.array(t.at(m)) for name, m in zip(("proximal", "distal"), MARKER_S_MM)}
    return t


def to_px(x_mm, y_mm, mm_per_px=MM_PER_PX, base_px=BASE_PX):
    return base_px[0] + np.asarray(x_mm) / mm_per_px, base_px[1] - np.asarray(y_mm) / mm_per_px


def render(truth: Truth, *, mm_per_px=MM_PER_PX, base_px=BASE_PX, noise=3.0, blur=0.6, rng=None,
           markers=True, base_disc=True, distractor_px=None, occlude_px=None, factor=4) -> np.ndarray:
    """BGR uint8 frame of ``truth``. ``distractor_px``: (u, v, r) red disc elsewhere;
    ``occlude_px``: (u, v, r) light-grey disc painted over everything (an occluder)."""
    h, w = SIZE
    hi = np.empty((h * factor, w * factor, 3), np.uint8)
    grad = np.linspace(205, 185, w * factor, dtype=np.float32)[None, :, None]
    hi[:] = np.clip(grad + np.array([0, 3, 6], np.float32), 0, 255).astype(np.uint8)
    shift = 4
    scale = factor * (1 << shift)

    def hp(u, v):  # low-res pixel coordinates -> fixed-point high-res coordinates (pixel centres)
        return np.stack([np.round((np.asarray(u) * factor + (factor - 1) / 2) * (1 << shift)),
                         np.round((np.asarray(v) * factor + (factor - 1) / 2) * (1 << shift))], -1).astype(np.int32)

    r_cath = DIAMETER_MM / 2 / mm_per_px
    u0, v0 = base_px
    sheath = hp([0, u0, u0, 0], [v0 - 1.3 * r_cath, v0 - 1.3 * r_cath, v0 + 1.3 * r_cath, v0 + 1.3 * r_cath])
    cv2.fillPoly(hi, [sheath], (70, 70, 70), cv2.LINE_8, shift)
    step = max(1, int(0.05 / (truth.s_mm[1] - truth.s_mm[0])))
    u, v = to_px(truth.x_mm[::step], truth.y_mm[::step], mm_per_px, base_px)
    phi = truth.phi[::step]
    nu, nv = -np.sin(phi), -np.cos(phi)          # image normal of the tangent (cos φ, -sin φ)
    left = hp(u + r_cath * nu, v + r_cath * nv)
    right = hp(u - r_cath * nu, v - r_cath * nv)
    cv2.fillPoly(hi, [np.vstack([left, right[::-1]])], (38, 36, 34), cv2.LINE_8, shift)
    if base_disc:
        cv2.circle(hi, tuple(hp(u0, v0)), int(BASE_RADIUS_MM / mm_per_px * scale), (40, 185, 30), -1, cv2.LINE_8, shift)
    if markers:
        for m in truth.markers_mm.values():
            mu, mv = to_px(m[0], m[1], mm_per_px, base_px)
            cv2.circle(hi, tuple(hp(mu, mv)), int(MARKER_RADIUS_MM / mm_per_px * scale), (35, 30, 215), -1, cv2.LINE_8, shift)
    if distractor_px is not None:
        du, dv, dr = distractor_px
        cv2.circle(hi, tuple(hp(du, dv)), int(dr * scale), (30, 25, 220), -1, cv2.LINE_8, shift)
    if occlude_px is not None:
        ou, ov, orad = occlude_px
        cv2.circle(hi, tuple(hp(ou, ov)), int(orad * scale), (196, 199, 203), -1, cv2.LINE_8, shift)
    img = cv2.resize(hi, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        rng = np.random.default_rng(0) if rng is None else rng
        img = img + rng.normal(0.0, noise, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def test_rendered_frame_puts_markers_and_base_where_truth_says():
    t = shape(curvature_profile(0.03))
    img = render(t, noise=0.0, blur=0.0)
    u0, v0 = (int(c) for c in BASE_PX)
    assert img[v0, u0, 1] > 150 and img[v0, u0, 2] < 80                        # green base disc
    for m in t.markers_mm.values():
        u, v = (int(round(c)) for c in to_px(*m))
        assert img[v, u, 2] > 180 and img[v, u, 1] < 60                          # red marker
    um, vm = (int(round(c)) for c in to_px(*t.at(30.0)))
    assert img[vm, um].max() < 60                                                 # dark catheter
    assert img[5, 320].min() > 150                                                # light background
    assert abs(t.tip_angle_deg - np.degrees(0.03 * (10 + 30 + 7.5))) < 1e-3       # ∫κ ds analytic
