"""Tip force from the tip position: the PRB 3R about the predicted free shape (thesis ch. 3).

The angle method (``CatheterModel.force``) reads the force magnitude along the contact
direction from the tip angle alone. The camera also gives the tip *position*; this module reads
the same force magnitude F (N, along the same direction u) from it, and ``fuse`` joins the two
by their uncertainties. The model of the tip pose [x, y, φ] (m, m, rad) under the force:

    pose(F) = p_free(φ_free) + [PRB(F·u / g; Θ⁰) − PRB(0; Θ⁰)] + [c_δ·F·u_x, 0, 0]

* Θ⁰ = ``CatheterModel.free_configuration(φ_free, handle, rate)``: the PRB rest angles of the
  free shape the handle history predicts (push/pull blend and the wire-drag shift);
  PRB(F; Θ⁰) the chain's equilibrium pose under the tip force (eqs 3.2-3.4, the springs about
  Θ⁰: ``PRB3R.statics``), g the calibration's ``force_gain`` (the angle method's own factor);
* p_free the measured free tip (the calibration's free-tip table, which includes the body's
  settled slip in the sheath, where the PRB's base is fixed) moved by the PRB's change of pose
  from the settled push-branch shape to Θ⁰; the PRB's own free pose without a table;
* c_δ the slip compliance in the sheath (``tip_compliance.slip_m_per_n``): the PRB was fitted on
  poses corrected for the slip, so the load's slip is added here.

F̂ minimises rᵀC⁻¹r over the position residual r = observed − predicted (x, y), C its
covariance: the camera's tip position noise, the predicted free angle's error along the free
curve's tangent ∂p_free/∂φ_free (which moves x, y and φ together: the source of the two
estimates' correlation), and a free-position error the angle does not explain (measured on the
calibration session's free-space frequency record: ``bench/pose_free_error.py``). σ_F =
1/√(gᵀC⁻¹g), g = ∂(x, y)/∂F = J·H⁻¹·Jᵀ·u (``PRB3R.pose_sensitivity``: eq 3.3's Jᵀ through the
stability Hessian).

Why along the angle method's direction and not a force vector (fx, fy) from the whole pose:
near the bench's working shapes a force along the tip and one across it move [x, y, φ] almost
alike (their sensitivities are nearly parallel), so the pose does not tell the direction; the
vector fit's component along the normal read 15-20 % low on the bench with a σ of 5-8 gf.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from slave.estimation.model import CatheterModel

_EPS_PHI = 1e-4
"""Step in free angle (rad) of the free curve's tangent by central difference."""


@dataclass(frozen=True)
class PoseNoise:
    """Standard deviations of the pose residual's parts (SI)."""

    tip_position: float
    """Camera's tip position per frame, m."""
    tip_angle: float
    """Camera's tip angle per frame, rad."""
    free_angle: float
    """Predicted free angle, rad (moves the whole free pose along its curve)."""
    free_position: float
    """Free tip position the predicted free angle does not explain, m (per axis)."""


@dataclass(frozen=True)
class PoseForce:
    """Tip-position force estimate for one frame (SI units)."""

    force: float
    """Force magnitude along the given direction, N (signed: < 0 when the tip sits where a pull
    would put it)."""
    sigma: float
    """Its standard deviation, N (linearised: 1/√(gᵀC⁻¹g))."""
    gain: np.ndarray
    """(3,) ∂F̂/∂r, N/m and N/rad: how the estimate answers a residual of the pose [x, y, φ]
    (0 on φ: the tip angle is the angle method's; for the fusion's correlation)."""
    residual_cov: np.ndarray
    """3×3 covariance C of the pose residual (m², m·rad, rad²)."""
    misfit: float
    """Normalised misfit rᵀC⁻¹r of the position at the estimate (χ², one degree of freedom)."""
    valid: bool
    reason: str = ""
    """Why it is not valid (empty when it is)."""


def _invalid(reason: str) -> PoseForce:
    return PoseForce(math.nan, math.nan, np.full(3, math.nan), np.full((3, 3), math.nan), math.nan, False, reason)


def free_pose(model: CatheterModel, phi_free: float, handle: float | None = None, rate: float = 0.0) -> np.ndarray:
    """Predicted free tip pose [x (m), y (m), φ (rad)] as the camera sees it at free angle
    ``phi_free`` (rad), handle ``handle`` (m) and free-angle rate ``rate`` (rad/s): the
    calibration's measured free tip (push branch, settled) moved by the PRB's pose change from
    that settled shape to ``free_configuration(phi_free, handle, rate)``; the PRB's free pose
    when the calibration has no free-tip table."""
    prb = model.prb
    pose = np.asarray(prb.pose(model.free_configuration(phi_free, handle, rate)), dtype=float)
    table = model.free_tip_table
    if table is None:
        return pose
    settled = np.asarray(prb.pose(model.free_configuration(phi_free)), dtype=float)
    measured = np.array([table.along(phi_free, 0.0), table.along(phi_free, 0.5 * math.pi), phi_free])
    return measured + (pose - settled)


def free_tangent(model: CatheterModel, phi_free: float, handle: float | None = None, rate: float = 0.0) -> np.ndarray:
    """∂(free pose)/∂φ_free (m/rad, m/rad, 1): where an error of the predicted free angle moves
    the predicted free pose."""
    lo = free_pose(model, phi_free - _EPS_PHI, handle, rate)
    hi = free_pose(model, phi_free + _EPS_PHI, handle, rate)
    return (hi - lo) / (2 * _EPS_PHI)


def residual_covariance(tangent: np.ndarray, noise: PoseNoise) -> np.ndarray:
    """C (3×3) of the residual observed − predicted pose (m², m·rad, rad²): camera noise on
    x, y, φ, the free angle's error along ``tangent`` and the unexplained free position."""
    pos2 = noise.tip_position ** 2 + noise.free_position ** 2
    t = np.asarray(tangent, dtype=float)
    return np.diag([pos2, pos2, noise.tip_angle ** 2]) + noise.free_angle ** 2 * np.outer(t, t)


def estimate(model: CatheterModel, tip: np.ndarray, phi_free: float, handle: float | None, rate: float,
             noise: PoseNoise, direction: float, start: float = 0.0, slip: float = 0.0,
             max_misfit: float = 16.0, max_force: float = 1.0) -> PoseForce:
    """The force magnitude (N) along ``direction`` (rad, base frame) whose PRB equilibrium about
    the predicted free shape best explains the observed tip position (``tip`` = [x, y, φ], m, m,
    rad; see the module docstring): generalised least squares over the position's residual,
    whose covariance (the first two rows of C) carries the predicted free angle's error along
    the free curve. The tip angle is left to the angle method; ``fuse`` joins the two.

    The direction is the angle method's (the wall normal leaned by friction): the pose does not
    tell it, a force along the tip and one across it moving the tip pose almost alike.
    ``start``: first guess in N; ``slip``: the slip compliance c_δ, m/N. Not valid (with the
    reason) when there is no tip position, no stable equilibrium explains it, the misfit χ²
    exceeds ``max_misfit`` (the model does not describe the frame), the force reaches
    ``max_force`` (N), or the position does not depend on the force (ill-conditioned)."""
    tip = np.asarray(tip, dtype=float)
    if tip.shape != (3,) or not np.all(np.isfinite(tip[:2])):
        return _invalid("no tip position (angle-only observation)")
    if not (math.isfinite(phi_free) and math.isfinite(direction)):
        return _invalid("no predicted free angle or force direction")
    prb, g = model.prb, model.force_gain
    u = np.array([math.cos(direction), math.sin(direction)])
    rest = np.asarray(model.free_configuration(phi_free, handle, rate), dtype=float)
    base = free_pose(model, phi_free, handle, rate) - np.asarray(prb.pose(rest), dtype=float)
    cov = residual_covariance(free_tangent(model, phi_free, handle, rate), noise)
    cxy = cov[:2, :2]
    white = np.linalg.inv(np.linalg.cholesky(cxy))            # W·r has unit covariance
    cache: dict[float, tuple[np.ndarray, np.ndarray] | None] = {}

    def solve(f: float):
        if f not in cache:
            try:
                th = np.asarray(prb.statics(f * u[0] / g, f * u[1] / g, 0.0, rest=rest), dtype=float)
                p = np.asarray(prb.pose(th), dtype=float) + base
                p[0] += slip * f * u[0]
                cache[f] = (p, th)
            except ValueError:
                cache[f] = None
        return cache[f]

    def slope(f: float) -> np.ndarray | None:
        """∂[x, y]/∂F along u (m/N): J·H⁻¹·Jᵀ (``PRB3R.pose_sensitivity``) on the direction."""
        got = solve(f)
        if got is None:
            return None
        sens = np.asarray(prb.pose_sensitivity(got[1], f * u[0] / g, f * u[1] / g), dtype=float)[:2, :2] @ u / g
        return sens + np.array([slip * u[0], 0.0])

    def res(x: np.ndarray) -> np.ndarray:
        got = solve(float(x[0]))
        return np.full(2, 1e3) if got is None else white @ (tip[:2] - got[0][:2])

    def res_jac(x: np.ndarray) -> np.ndarray:
        s_ = slope(float(x[0]))
        return np.zeros((2, 1)) if s_ is None else -(white @ s_)[:, None]

    f0 = min(max(float(start), -0.9 * max_force), 0.9 * max_force) if math.isfinite(start) else 0.0
    sol = least_squares(res, [f0], jac=res_jac, bounds=([-max_force], [max_force]), method="trf",
                        x_scale=0.01, xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=50)
    f = float(sol.x[0])
    s_ = slope(f)
    if s_ is None:
        return _invalid("no stable PRB equilibrium explains the tip position")
    info = float(s_ @ np.linalg.solve(cxy, s_))
    if not info > 0 or not math.isfinite(info):
        return _invalid("the tip position does not depend on the force (ill-conditioned)")
    sigma = 1.0 / math.sqrt(info)
    gain = np.append(np.linalg.solve(cxy, s_) / info, 0.0)
    misfit = float(np.sum(res(sol.x) ** 2))
    reason = ""
    if misfit > max_misfit:
        reason = f"tip position misfit χ² {misfit:.3g} > {max_misfit:.3g}: the model does not explain the frame"
    elif abs(f) >= 0.999 * max_force:
        reason = f"pose force reached the bound {max_force:.3g} N"
    return PoseForce(f, sigma, gain, cov, misfit, reason == "", reason)


def fuse(angle_force: float, angle_sigma: float, angle_slope: float, pose: PoseForce) -> tuple[float, float, float]:
    """Inverse-variance fusion of the angle method's force ``angle_force`` (N, σ
    ``angle_sigma``; ``angle_slope`` = dF/dφ, N/rad, its answer to the tip angle's residual)
    with the pose estimate along the same direction.

    Their errors correlate through the residual both read (the predicted free angle moves the
    predicted tip angle and position together): the angle method's error is slope·r_φ, the
    pose estimate's K·r (``PoseForce.gain``), so their covariance is c = slope·Kᵀ·C·e_φ. The
    best linear combination F_a + w·(F_p − F_a) has w = (σ_a² − c)/(σ_a² + σ_p² − 2c); w is
    held in [0, 1] so that the fusion stays between the two estimates. Returns (force (N),
    σ (N), w); the angle method's own figures (w = 0) when the pose estimate is not valid."""
    if not (pose.valid and math.isfinite(pose.force) and math.isfinite(pose.sigma) and math.isfinite(angle_sigma)
            and math.isfinite(angle_force) and math.isfinite(angle_slope)):
        return angle_force, angle_sigma, 0.0
    c = float(angle_slope * pose.gain @ pose.residual_cov[:, 2])
    va, vp = angle_sigma ** 2, pose.sigma ** 2
    den = va + vp - 2 * c
    if not den > 0:
        return angle_force, angle_sigma, 0.0
    w = min(max((va - c) / den, 0.0), 1.0)
    var = (1 - w) ** 2 * va + w ** 2 * vp + 2 * w * (1 - w) * c
    return angle_force + w * (pose.force - angle_force), math.sqrt(max(var, 0.0)), w
