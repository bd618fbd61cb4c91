"""Free-space kinematic models of the flexing tip (thesis §5.3).

* Constant curvature: the tip is one circular arc leaving the base point with zero slope.
* The D-H model of Table 5.1: two prismatic offsets (d1, d2) to the start of the
  constant-curvature section, the arc as rotation θ1 / chord d3 / rotation θ2, and two
  prismatic offsets (d4, d5) to the end point of the flexing section (eqs 5.3-5.8).

Planar base frame of docs/architecture.md: x along the sheath, y toward the bending side; lengths in m,
angles in rad. The D-H frame {0} has z0 along x_b and y0 along y_b (a rotation about Y0
relates the two, §5.3.1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate, optimize

from shared.models._check import finite_array, positive

# Table 5.1 joint-variable limits, SI (the thesis gives mm and fractions of π)
TABLE_5_1_LIMITS = {
    "d1": (0.0193, 0.0200),
    "d2": (0.0, 0.004),
    "theta1": (0.0, math.pi / 2.15),
    "d3": (0.0332, 0.0400),
    "theta2": (math.pi / 2, math.pi / 1.03),
    "d4": (0.0, 0.00204),
    "d5": (0.00964, 0.0100),
}
JOINTS = ("d1", "d2", "theta1", "d3", "theta2", "d4", "d5")


# ---------------------------------------------------------------------- constant curvature
def arc_pose(kappa, length: float) -> np.ndarray:
    """[x, y, φ] (..., 3) of the end of an arc of curvature ``kappa`` (1/m) and ``length`` (m)
    leaving the origin along +x."""
    L = positive("length", length)
    k = finite_array("kappa", kappa)
    phi = k * L
    small = np.abs(phi) < 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(small, L * (1 - phi ** 2 / 6), np.sin(phi) / np.where(small, 1.0, k))
        y = np.where(small, L * (phi / 2 - phi ** 3 / 24), (1 - np.cos(phi)) / np.where(small, 1.0, k))
    return np.stack([x, y, phi], axis=-1)


def arc_points(kappa: float, length: float, n: int = 50) -> np.ndarray:
    """(n, 2) points of the constant-curvature arc, evenly spaced in arc length."""
    L = positive("length", length)
    k = float(finite_array("kappa", kappa))
    s = np.linspace(0.0, L, n)
    if abs(k * L) < 1e-9:
        return np.column_stack([s, 0.5 * k * s ** 2])
    return np.column_stack([np.sin(k * s) / k, (1.0 - np.cos(k * s)) / k])


def fit_arc(points) -> float:
    """Curvature (1/m) of the arc through the origin with zero slope that best fits
    ``points`` (N, 2) in the least-squares distance sense (Table 5.2's constant-curvature model).

    The algebraic fit κ(x² + y²)/2 − y = 0 starts a geometric refinement of the
    point-to-circle distances."""
    p = finite_array("points", points, (2,))
    if p.ndim != 2 or len(p) < 2:
        raise ValueError("points must be an (N, 2) array with N >= 2")
    r2 = np.sum(p ** 2, axis=1)
    k0 = 2.0 * np.sum(p[:, 1] * r2) / np.sum(r2 ** 2)

    def dist(k):
        k = float(k[0])
        if abs(k) < 1e-12:
            return p[:, 1]
        c = np.array([0.0, 1.0 / k])
        return np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]) - abs(1.0 / k)

    sol = optimize.least_squares(dist, [k0], xtol=1e-14, ftol=1e-14)
    return float(sol.x[0])


# ------------------------------------------------------------------------- D-H model
def _dh(alpha, a, d, theta):
    """Modified (Craig) D-H link transform: RotX(α_{i−1})·TransX(a_{i−1})·RotZ(θ_i)·TransZ(d_i)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    shape = np.broadcast(alpha, a, d, theta).shape
    T = np.zeros(shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 3] = ct, -st, a
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st * ca, ct * ca, -sa, -sa * d
    T[..., 2, 0], T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = st * sa, ct * sa, ca, ca * d
    T[..., 3, 3] = 1.0
    return T


@dataclass(frozen=True)
class DHTip:
    """Joint variables of the Table 5.1 model (m and rad)."""

    d1: float
    d2: float
    theta1: float
    d3: float
    theta2: float
    d4: float
    d5: float

    def as_array(self) -> np.ndarray:
        return np.array([self.d1, self.d2, self.theta1, self.d3, self.theta2, self.d4, self.d5])

    def within_limits(self, limits=None, tol: float = 1e-12) -> bool:
        lim = TABLE_5_1_LIMITS if limits is None else limits
        return all(lim[n][0] - tol <= getattr(self, n) <= lim[n][1] + tol for n in JOINTS)


def dh_transform(q) -> np.ndarray:
    """⁰₇T (..., 4, 4) of joint variables ``q`` (..., 7) = [d1, d2, θ1, d3, θ2, d4, d5]:
    the product of Table 5.1's link transforms (equals eq 5.3)."""
    q = finite_array("q", q, (7,))
    d1, d2, t1, d3, t2, d4, d5 = np.moveaxis(q, -1, 0)
    h = math.pi / 2
    rows = [(0.0, 0.0, d1, 0.0), (-h, 0.0, d2, -h), (h, 0.0, 0.0, -(h - t1)), (-h, 0.0, d3, 0.0),
            (h, 0.0, 0.0, t2), (h, 0.0, d4, h), (h, 0.0, d5, 0.0)]
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
    for alpha, a, d, theta in rows:
        T = T @ _dh(alpha, a, d, np.broadcast_to(theta, d1.shape))
    return T


def dh_pose(q) -> np.ndarray:
    """Planar end-point pose [x, y, Φ] (..., 3) in the base frame: x_b = z0, y_b = y0, and the
    tip direction is z7, so Φ = θ1 + θ2 − π/2 (eq 5.5)."""
    T = dh_transform(q)
    x, y = T[..., 2, 3], T[..., 1, 3]
    phi = np.arctan2(T[..., 1, 2], T[..., 2, 2])          # z7 = (cos Φ, sin Φ) in (x_b, y_b)
    return np.stack([x, y, phi], axis=-1)


def dh_jacobian(q) -> np.ndarray:
    """Planar position Jacobian ᵇJ_v (..., 2, 7) with respect to [d1, d2, θ1, d3, θ2, d4, d5] (eq 5.4)."""
    q = finite_array("q", q, (7,))
    d1, d2, t1, d3, t2, d4, d5 = np.moveaxis(q, -1, 0)
    s12, c12 = np.sin(t1 + t2), np.cos(t1 + t2)
    one, zero = np.ones_like(d1), np.zeros_like(d1)
    jx = [one, zero, d5 * c12 + d4 * s12 - d3 * np.sin(t1), np.cos(t1), d5 * c12 + d4 * s12, -c12, s12]
    jy = [zero, one, d5 * s12 - d4 * c12 + d3 * np.cos(t1), np.sin(t1), d5 * s12 - d4 * c12, -s12, -c12]
    return np.stack([np.stack(jx, axis=-1), np.stack(jy, axis=-1)], axis=-2)


def dh_from_shape(s, x, y, arc_start: float = 0.02, arc_end: float = 0.06,
                  curvature=None, theta1: str = "chord") -> DHTip:
    """Joint variables of the Table 5.1 model for a measured free-space centreline (arc
    length ``s``, points ``x``, ``y``; m) whose constant-curvature section runs from
    ``arc_start`` to ``arc_end`` (m of arc length; 2-6 cm in the thesis) and whose last point
    is the end point P7 of the flexing section.

    d1, d2 place the arc start P2; θ1 is the slope of the chord P2→P4 (``theta1="chord"``,
    the thesis' method 1: exact for any known shape) or the mean of the tangent angles at the
    arc ends (``theta1="curvature"``, eq 5.8, tangents by integrating ``curvature`` (1/m, same
    samples) — equal to the chord slope when the section really is an arc); d3 is the chord;
    θ2 follows from the end angle Φ (eq 5.5); d4, d5 are the offsets from the arc end to P7
    across and along the tip (eqs 5.6, 5.7). The end angle comes from ``curvature`` when
    given, otherwise from the points."""
    s = finite_array("s", s)
    x = finite_array("x", x)
    y = finite_array("y", y)
    if s.ndim != 1 or s.shape != x.shape or s.shape != y.shape or s.size < 5:
        raise ValueError("s, x, y must be equal-length 1-D arrays with >= 5 samples")
    if np.any(np.diff(s) <= 0):
        raise ValueError("s must be strictly increasing")
    if not (s[0] <= arc_start < arc_end <= s[-1]):
        raise ValueError(f"arc_start, arc_end must satisfy {s[0]:g} <= arc_start < arc_end <= {s[-1]:g} m")
    if curvature is not None:
        k = finite_array("curvature", curvature)
        if k.shape != s.shape:
            raise ValueError("curvature must have one value per sample of s")
        tangent = integrate.cumulative_trapezoid(k, s, initial=0.0)
    else:
        tangent = np.unwrap(np.arctan2(np.gradient(y, s), np.gradient(x, s)))
    phi3, phi4 = np.interp([arc_start, arc_end], s, tangent)
    p2 = np.array([np.interp(arc_start, s, x), np.interp(arc_start, s, y)])
    p4 = np.array([np.interp(arc_end, s, x), np.interp(arc_end, s, y)])
    p7 = np.array([x[-1], y[-1]])
    Phi = float(tangent[-1])
    if theta1 == "chord":
        th1 = math.atan2(p4[1] - p2[1], p4[0] - p2[0])
    elif theta1 == "curvature":
        if curvature is None:
            raise ValueError("curvature is required when theta1='curvature'")
        th1 = 0.5 * (phi3 + phi4)                                  # eq 5.8
    else:
        raise ValueError(f"theta1 must be 'chord' or 'curvature', got {theta1!r}")
    d3 = float(np.hypot(*(p4 - p2)))
    theta2 = math.pi / 2 + Phi - th1                               # eq 5.5
    delta = p7 - p4
    d4 = float(delta @ np.array([math.sin(Phi), -math.cos(Phi)]))  # eq 5.6 (signed)
    d5 = float(delta @ np.array([math.cos(Phi), math.sin(Phi)]))   # eq 5.7
    return DHTip(d1=float(p2[0]), d2=float(p2[1]), theta1=float(th1), d3=d3, theta2=float(theta2),
                 d4=d4, d5=d5)


def dh_workspace(limits=None, n: int = 5, revolve: int = 0) -> np.ndarray:
    """End points of the Table 5.1 model with every joint variable on an ``n``-point grid of
    its range: (n⁷, 2) planar points, or with ``revolve`` > 0 the 3-D workspace obtained by
    turning the plane about the sheath axis through ``revolve`` angles θr ∈ [0, 2π) (Fig 5.9):
    (n⁷·revolve, 3) points [x_b, y_b·cos θr, y_b·sin θr]."""
    lim = TABLE_5_1_LIMITS if limits is None else limits
    if not isinstance(n, int) or n < 2:
        raise ValueError(f"n must be an int >= 2, got {n!r}")
    axes = [np.linspace(*lim[name], n) for name in JOINTS]
    q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 7)
    pts = dh_pose(q)[:, :2]
    if revolve <= 0:
        return pts
    th = np.linspace(0.0, 2 * math.pi, revolve, endpoint=False)
    return np.concatenate([np.column_stack([pts[:, 0], pts[:, 1] * math.cos(t), pts[:, 1] * math.sin(t)])
                           for t in th])
