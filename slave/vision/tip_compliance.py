"""Tip force from the camera: the elastic change of shape between the free and the loaded frame.

At one handle state the pull wire sets the intrinsic curvature of the flexing section whatever
the load, so everything that changes between the free frame and the loaded frame is the
catheter's elastic answer to the tip force F (N, base frame). Three compliances take part:

- bending of the flexing section, eq 2.4: Δκ(s) = c_E·M(s), c_E = 1/EI, with the moment of
  the tip force about the point r(s), M(s) = ((P − r(s)) × F)_z;
- rotation of the body in the sheath, ψ = c_ψ·M(b), about the catheter's base point b;
- axial slip in the sheath, Δδ = c_δ·F_x (x along the sheath).

Integrated along the catheter (small rotations), the tip pose [P, φ] moves by

    Δφ = c_ψ·M(b) + c_E·∫₀ᴸ M(s) ds
    ΔP = c_δ·F_x·e_x + c_ψ·M(b)·e_z × (P̄ − b̄) + c_E·∫₀ᴸ M(s)·e_z × (P̄ − r̄(s)) ds

i.e. [ΔP; Δφ] = (c_δ·G_δ + c_ψ·G_ψ + c_E·G_E)·F = C·F, where the moments use the loaded shape
(where the balance holds) and the lever arms of the displacement the mean of the free and the
loaded shape (the chord of a rotation, exact to second order). Everything in G comes from
the frames: the loaded and free centerlines and the marker tip poses. Material points are
matched through the visible length: the base point lies δ = (visible length) − (flex + rigid
tip length) along the sheath axis from the sheath exit (δ < 0: drawn in), and the part of the
body inside the sheath is taken straight along it.

Why not the curvature itself: the contact changes the curvature by ~1 1/m against ~30 1/m of
intrinsic curvature, below the bias of curvature read from a frame (a second derivative of the
traced line), while the base rotation and slip move the tip by millimetres, which the markers
see to ~0.02 mm. The compliances c = (c_δ, c_ψ, c_E) are fitted by (robust) linear least squares
on samples with a measured force (a calibration session); then F̂ = argmin |W(C F − [ΔP; Δφ])|
and the force index is λ_C = |F̂| (N), classified like eq 5.10's λ (eq 5.11, one Gaussian per
range, equal priors).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.integrate import trapezoid
from scipy.optimize import least_squares

from slave.vision.force_index import ForceRangeClassifier

ANGLE_WEIGHT_M = 8e-3
"""Weight of the tip angle against the tip position in the force fit (m per rad): the markers
read the angle as a position difference over their spacing (8 mm on the bench's tip), so one
radian counts as that many metres of displacement."""
FIT_RESIDUAL_SCALE_M = 1e-4
"""Residual of a sample's (weighted) pose change beyond which the compliance fit counts it
less (m): about what the markers and the traced centerline leave of a well-modelled sample."""
SAMPLE_SPACING_M = 0.5e-3
"""Spacing of the straight stretch inside the sheath that is added before the visible curve, m."""


@dataclass(frozen=True)
class ShapeView:
    """What one static state shows the camera: the centerline (mm from the sheath exit, base
    frame) and the tip pose [x, y, φ] (m, m, rad: distal end of the rigid tip, from the markers)."""

    s_mm: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    tip: np.ndarray

    def __post_init__(self) -> None:
        s, x, y = (np.asarray(v, dtype=float) for v in (self.s_mm, self.x_mm, self.y_mm))
        tip = np.asarray(self.tip, dtype=float)
        if s.ndim != 1 or s.size < 4 or x.shape != s.shape or y.shape != s.shape:
            raise ValueError("s_mm, x_mm, y_mm must be 1-D arrays of one length (>= 4 samples)")
        if tip.shape != (3,):
            raise ValueError(f"tip must be [x, y, phi], got shape {tip.shape}")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(x)) and np.all(np.isfinite(y))
                and np.all(np.isfinite(tip))):
            raise ValueError("ShapeView: centerline and tip must be finite")
        if np.any(np.diff(s) <= 0):
            raise ValueError("s_mm must increase")
        for name, v in (("s_mm", s), ("x_mm", x), ("y_mm", y), ("tip", tip)):
            object.__setattr__(self, name, v)

    @classmethod
    def mean_of(cls, centerlines: Sequence, tips: Sequence[np.ndarray | None]) -> "ShapeView":
        """Average of exposures of one static state: the centerlines (``Centerline``: a 0.5-mm
        grid from the base, then the tip end) on their common grid, then their mean tip end
        (the visible length, which places the base point); the mean of the tip poses that were
        found (None or NaN entries: markers lost in that exposure)."""
        if not centerlines:
            raise ValueError("centerlines: need at least one")
        n = min(len(c.s_mm) for c in centerlines) - 1          # grid samples short of every tip end
        seen = [np.asarray(t, dtype=float) for t in tips if t is not None and np.all(np.isfinite(t))]
        if not seen:
            raise ValueError("tips: the markers were found in none of the exposures")

        def mean(key: str) -> np.ndarray:
            return np.append(np.mean([getattr(c, key)[:n] for c in centerlines], axis=0),
                             np.mean([getattr(c, key)[-1] for c in centerlines]))
        return cls(mean("s_mm"), mean("x_mm"), mean("y_mm"), np.mean(seen, axis=0))


@dataclass(frozen=True)
class ComplianceBasis:
    """One loaded sample: the tip pose change [Δx, Δy, Δφ] (m, m, rad) and G (3×3×2): for
    compliances c, C = Σ_k c_k·G[:, k, :] maps the tip force (N) to that change."""

    change: np.ndarray
    G: np.ndarray

    def matrix(self, compliance: np.ndarray) -> np.ndarray:
        """C (3×2) for compliances [c_δ (m/N), c_ψ (rad/(N·m)), c_E (1/(N·m²))]."""
        return np.einsum("k,okf->of", np.asarray(compliance, dtype=float), self.G)


def _material_curve(view: ShapeView, flex_length: float, tip_length: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(material arc length s (m) from the base point, points (m), δ (m)) of the flexing
    section: the visible curve shifted by δ, the stretch in the sheath straight along −x."""
    s = view.s_mm * 1e-3
    r = np.stack([view.x_mm, view.y_mm], axis=1) * 1e-3
    delta = float(s[-1] - (flex_length + tip_length))
    if delta < 0:
        n = max(int(np.ceil(-delta / SAMPLE_SPACING_M)), 1)
        xh = np.linspace(delta, 0.0, n + 1)[:-1]
        s = np.concatenate([xh - delta, s - delta])
        r = np.vstack([np.stack([xh, np.zeros_like(xh)], axis=1), r])
    else:
        keep = s >= delta
        s, r = s[keep] - delta, r[keep]
    keep = s <= flex_length
    if np.count_nonzero(keep) < 4:
        raise ValueError("the centerline does not cover the flexing section (check flex_length and tip_length)")
    return s[keep], r[keep], delta


def _perp(v: np.ndarray) -> np.ndarray:
    """e_z × v (rows of 2-vectors); also the row a with a·F = (v × F)_z."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def compliance_basis(loaded: ShapeView, free: ShapeView, flex_length: float, tip_length: float) -> ComplianceBasis:
    """The tip pose change and its compliance basis G (see the module docstring) for one loaded
    sample and the free frame at the same handle state. Lengths in m: ``flex_length`` of the
    flexing section, ``tip_length`` of the rigid tip."""
    if not (flex_length > 0 and tip_length >= 0):
        raise ValueError("flex_length must be > 0 and tip_length >= 0 (m)")
    s, r, d_c = _material_curve(loaded, flex_length, tip_length)
    s_f, r_f, d_f = _material_curve(free, flex_length, tip_length)
    r_f = np.stack([np.interp(s, s_f, r_f[:, 0]), np.interp(s, s_f, r_f[:, 1])], axis=1)   # same material points
    P = loaded.tip[:2]
    b = np.array([d_c, 0.0])
    P_mid, r_mid, b_mid = 0.5 * (P + free.tip[:2]), 0.5 * (r + r_f), np.array([0.5 * (d_c + d_f), 0.0])
    m_row = _perp(P - r)                                   # M(s) = m_row(s)·F
    m_base = _perp(P - b)                                       # M(b) = m_base·F
    G = np.zeros((3, 3, 2))
    G[0, 0] = (1.0, 0.0)                                        # slip: Δx = c_δ·F_x
    G[:2, 1] = np.outer(_perp(P_mid - b_mid), m_base)           # base rotation: ψ·e_z × (P̄ − b̄)
    G[2, 1] = m_base                                            #                Δφ = ψ
    G[:2, 2] = trapezoid(_perp(P_mid - r_mid)[:, :, None] * m_row[:, None, :], s, axis=0)
    G[2, 2] = trapezoid(m_row, s, axis=0)                       # bending: Δφ = c_E·∫M ds
    return ComplianceBasis(loaded.tip - free.tip, G)


def _weights(angle_weight_m: float) -> np.ndarray:
    """W of the force fit: the rows [Δx, Δy, Δφ] scaled to metres."""
    return np.array([1.0, 1.0, angle_weight_m])


@dataclass(frozen=True)
class TipCompliance:
    """The three compliances of the module docstring: c_δ (m/N, slip in the sheath), c_ψ
    (rad/(N·m), rotation in the sheath), c_E = 1/EI (1/(N·m²), bending)."""

    slip: float
    rotation: float
    bending: float
    angle_weight_m: float = ANGLE_WEIGHT_M

    def __post_init__(self) -> None:
        for name in ("slip", "rotation", "bending", "angle_weight_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.bending <= 0:
            raise ValueError("bending (1/EI) must be > 0")

    @property
    def vector(self) -> np.ndarray:
        return np.array([self.slip, self.rotation, self.bending])

    @property
    def ei(self) -> float:
        """Bending stiffness EI, N·m²."""
        return 1.0 / self.bending

    def _w(self) -> np.ndarray:
        return _weights(self.angle_weight_m)

    @classmethod
    def fit(cls, bases: Sequence[ComplianceBasis], forces: np.ndarray,
            angle_weight_m: float = ANGLE_WEIGHT_M) -> "TipCompliance":
        """Compliances from samples with a measured tip force (N×2, N): the pose changes are
        linear in (c_δ, c_ψ, c_E) once F is known. Robust least squares (soft-L1 beyond
        ``FIT_RESIDUAL_SCALE_M``), so that a sample the model does not describe (a marker
        mistaken, a tip that slipped off between the frames) does not bend the fit."""
        f = np.asarray(forces, dtype=float)
        if f.shape != (len(bases), 2) or len(bases) < 2:
            raise ValueError("forces must be N×2 (N) for N >= 2 bases")
        if not np.all(np.isfinite(f)):
            raise ValueError("forces must be finite")
        w = _weights(angle_weight_m)
        A = np.vstack([(b.G @ fi) * w[:, None] for b, fi in zip(bases, f)])          # rows: obs, cols: c_k
        y = np.concatenate([b.change * w for b in bases])
        c, *_ = np.linalg.lstsq(A, y, rcond=None)
        if not c[2] > 0:
            raise ValueError(f"fitted bending compliance is not positive ({c[2]:.3g}): the loads did not bend "
                             "the catheter, or the force sign is wrong")
        scale = np.where(np.abs(c) > 0, np.abs(c), c[2])                          # unknowns of order 1
        sol = least_squares(lambda x: A @ (x * scale) - y, np.sign(c) + (c == 0), loss="soft_l1",
                            f_scale=FIT_RESIDUAL_SCALE_M)
        c = sol.x * scale
        return cls(float(max(c[0], 0.0)), float(max(c[1], 0.0)), float(c[2]), angle_weight_m)

    def force(self, basis: ComplianceBasis) -> np.ndarray:
        """F̂ (N, base frame): weighted least squares of C·F = [ΔP; Δφ]."""
        w = self._w()
        f, *_ = np.linalg.lstsq(basis.matrix(self.vector) * w[:, None], basis.change * w, rcond=None)
        return f


def compliance_force_index(basis: ComplianceBasis, compliance: TipCompliance) -> float:
    """λ_C = |F̂| (N): the magnitude of the tip force the shape change implies."""
    return float(np.hypot(*compliance.force(basis)))


def fit_force_ranges(bases: Sequence[ComplianceBasis], forces: np.ndarray,
                     ranges: np.ndarray) -> tuple[TipCompliance, ForceRangeClassifier, np.ndarray]:
    """Calibration of the index from samples with a measured force (N×2, N) and their range
    (N): (the compliances, one Gaussian of λ_C per range (eq 5.11), λ_C per sample (N))."""
    c = TipCompliance.fit(bases, forces)
    lam = np.array([compliance_force_index(b, c) for b in bases])
    return c, ForceRangeClassifier.fit(lam, ranges), lam


def cross_validated_posteriors(bases: Sequence[ComplianceBasis], forces: np.ndarray, ranges: np.ndarray,
                               folds: Sequence[tuple[np.ndarray, np.ndarray]]
                               ) -> tuple[np.ndarray, np.ndarray, list[TipCompliance]]:
    """P(range | λ_C) per sample (N×3) and λ_C per sample (newtons, N) from the fold that did not
    train on it, and each fold's compliances: the compliances and the range Gaussians (eq 5.11)
    are both fitted on the training part only. ``folds``: (train, test) boolean masks."""
    f, r = np.asarray(forces, dtype=float), np.asarray(ranges)
    if f.shape != (len(bases), 2) or r.shape != (len(bases),):
        raise ValueError("forces must be N×2 and ranges N for N bases")
    post, lam, fits = np.zeros((len(r), 3)), np.zeros(len(r)), []
    for train, test in folds:
        tr, te = np.flatnonzero(train), np.flatnonzero(test)
        c, clf, _ = fit_force_ranges([bases[i] for i in tr], f[tr], r[tr])
        lam[te] = [compliance_force_index(bases[i], c) for i in te]
        post[te] = clf.posterior(lam[te])
        fits.append(c)
    return post, lam, fits
