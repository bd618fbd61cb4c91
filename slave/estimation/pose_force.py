"""Tip force from the full tip pose: the PRB 3R about the predicted free shape (thesis ch. 3).

The angle method (``CatheterModel.force``) reads the force magnitude along one assumed
direction from the tip angle alone. The camera also gives the tip *position*, which a force
moves by ~1 mm per gf across the tip, against ~0.02-0.1 mm of camera noise. This module turns
the whole pose [x, y, φ] (m, m, rad) into a force vector (fx, fy) (N, base frame):

    pose(F) = p_free(φ_free) + [PRB(F / g; Θ⁰) − PRB(0; Θ⁰)] + [c_δ·F_x, 0, 0]

* Θ⁰ = ``CatheterModel.free_configuration(φ_free, handle, rate)``: the PRB rest angles of the
  free shape the handle history predicts (push/pull blend and the wire-drag shift);
  PRB(F; Θ⁰) the chain's equilibrium pose under the tip force F (eqs 3.2-3.4 with the springs
  about Θ⁰, ``PRB3R.forward``), g the calibration's ``force_gain`` (the angle method's own
  factor, so both read the same force from the same angle);
* p_free the measured free tip (the calibration's free-tip table, which includes the body's
  settled slip in the sheath, where the PRB's base is fixed) shifted by the PRB's change of
  pose from the settled push-branch shape to Θ⁰; the PRB's own free pose without a table;
* c_δ the slip compliance in the sheath (``tip_compliance.slip_m_per_n``): the PRB was fitted on
  poses corrected for the slip, so the load's slip is added here.

F̂ minimises the generalised least squares rᵀC⁻¹r of the residual r = observed − pose(F), with
C (3×3) the covariance of that residual: the camera's tip position and angle noise, the
predicted free angle's error along the free curve's tangent ∂p_free/∂φ_free (it moves x, y and
φ together), and a free-position error the angle does not explain (measured on the
calibration session's free-space frequency record: ``bench/pose_free_error.py``). Its
covariance is Σ = (JᵀC⁻¹J)⁻¹, J = ∂pose/∂F (``PRB3R.pose_sensitivity``, eq 3.3's Jᵀ through
the stability Hessian). ``fuse`` combines it with the angle method's estimate along the
contact direction, accounting for the residual the two share (both read the same tip angle
and the same predicted free angle).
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
    """Full-pose force estimate for one frame (SI units)."""

    force: np.ndarray
    """(fx, fy), N, base frame."""
    cov: np.ndarray
    """2×2 covariance of ``force``, N²."""
    pose_jacobian: np.ndarray
    """3×2 ∂pose/∂F at the estimate, m/N and rad/N."""
    misfit: float
    """Normalised misfit rᵀC⁻¹r at the estimate (χ² with one degree of freedom)."""
    valid: bool
    reason: str = ""
    """Why it is not valid (empty when it is)."""

    def along(self, direction: float) -> tuple[float, float]:
        """(component (N), its σ (N)) along the unit vector at ``direction`` (rad)."""
        d = np.array([math.cos(direction), math.sin(direction)])
        return float(d @ self.force), float(math.sqrt(max(d @ self.cov @ d, 0.0)))


def _invalid(reason: str) -> PoseForce:
    nan2 = np.full(2, math.nan)
    return PoseForce(nan2, np.full((2, 2), math.nan), np.full((3, 2), math.nan), math.nan, False, reason)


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
             noise: PoseNoise, start: np.ndarray | None = None, slip: float = 0.0,
             max_misfit: float = 16.0, max_force: float = 1.0) -> PoseForce:
    """The force vector (N) whose PRB equilibrium about the predicted free shape best explains
    the observed tip pose ``tip`` [x, y, φ] (m, m, rad); see the module docstring.

    ``start``: first guess (fx, fy) in N (the angle method's vector); ``slip``: the slip
    compliance c_δ, m/N. Not valid (with the reason) when no stable equilibrium explains the
    pose, the misfit χ² exceeds ``max_misfit`` (the model does not describe the frame), the
    force reaches ``max_force`` (N), or the sensitivity is singular."""
    tip = np.asarray(tip, dtype=float)
    if tip.shape != (3,) or not np.all(np.isfinite(tip)):
        return _invalid("no tip position (angle-only observation)")
    if not math.isfinite(phi_free):
        return _invalid("no predicted free angle")
    prb, g = model.prb, model.force_gain
    rest = np.asarray(model.free_configuration(phi_free, handle, rate), dtype=float)
    base = free_pose(model, phi_free, handle, rate) - np.asarray(prb.pose(rest), dtype=float)
    cov = residual_covariance(free_tangent(model, phi_free, handle, rate), noise)
    try:
        white = np.linalg.inv(np.linalg.cholesky(cov))          # r_w = W·r has unit covariance
    except np.linalg.LinAlgError:
        return _invalid("singular pose covariance")
    cache: dict[tuple[float, float], tuple[np.ndarray, np.ndarray] | None] = {}

    def solve(f: np.ndarray):
        key = (float(f[0]), float(f[1]))
        if key not in cache:
            try:
                th = prb.statics(f[0] / g, f[1] / g, 0.0, rest=rest)
                p = np.asarray(prb.pose(th), dtype=float) + base
                p[0] += slip * f[0]
                cache[key] = (p, np.asarray(th, dtype=float))
            except ValueError:
                cache[key] = None
        return cache[key]

    def jacobian(f: np.ndarray) -> np.ndarray | None:
        got = solve(f)
        if got is None:
            return None
        jac = np.asarray(prb.pose_sensitivity(got[1], f[0] / g, f[1] / g), dtype=float)[:, :2] / g
        jac[0, 0] += slip
        return jac

    def res(f: np.ndarray) -> np.ndarray:
        got = solve(f)
        return np.full(3, 1e3) if got is None else white @ (tip - got[0])

    def res_jac(f: np.ndarray) -> np.ndarray:
        jac = jacobian(f)
        return np.zeros((3, 2)) if jac is None else -white @ jac

    f0 = np.zeros(2) if start is None or not np.all(np.isfinite(start)) else np.clip(start, -0.9 * max_force,
                                                                                       0.9 * max_force)
    sol = least_squares(res, f0, jac=res_jac, bounds=(-max_force, max_force), method="trf",
                        x_scale=0.01, xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=50)
    jac = jacobian(sol.x)
    if jac is None:
        return _invalid("no stable PRB equilibrium explains the tip pose")
    info = jac.T @ np.linalg.solve(cov, jac)
    if not np.all(np.isfinite(info)) or np.linalg.cond(info) > 1e12:
        return _invalid("the pose does not determine the force (singular sensitivity)")
    fcov = np.linalg.inv(info)
    misfit = float(np.sum(res(sol.x) ** 2))
    reason = ""
    if misfit > max_misfit:
        reason = f"pose misfit χ² {misfit:.3g} > {max_misfit:.3g}: the model does not explain the frame"
    elif np.any(np.abs(sol.x) >= 0.999 * max_force):
        reason = f"pose force reached the bound {max_force:.3g} N"
    return PoseForce(sol.x.copy(), fcov, jac, misfit, reason == "", reason)


def fuse(angle_force: float, angle_sigma: float, angle_slope: float, pose: PoseForce,
         direction: float) -> tuple[float, float, float]:
    """Inverse-variance fusion along the contact direction ``direction`` (rad) of the angle
    method's force ``angle_force`` (N, σ ``angle_sigma``; ``angle_slope`` = dF/dφ, N/rad, its
    sensitivity to the tip angle) with the pose estimate's component along it.

    Both read the same angle residual r_φ (the same tip angle, the same predicted free angle),
    so their errors correlate: the angle method's is slope·r_φ, the pose estimate's K·r with
    K = Σ·JᵀC⁻¹, so their covariance along d is c = slope·dᵀ·Σ·J_φᵀ (J_φ the angle row of J).
    The best linear combination F_a + w·(F_p − F_a) has w = (σ_a² − c)/(σ_a² + σ_p² − 2c); w
    is held in [0, 1] so that a model error cannot pull the fusion outside the two estimates.
    Returns (force (N), σ (N), w); the angle method's own figures (w = 0) when the pose
    estimate is not valid."""
    fp, sp = pose.along(direction)
    if not (pose.valid and math.isfinite(fp) and math.isfinite(sp) and math.isfinite(angle_sigma)
            and math.isfinite(angle_force) and math.isfinite(angle_slope)):
        return angle_force, angle_sigma, 0.0
    d = np.array([math.cos(direction), math.sin(direction)])
    c = float(angle_slope * d @ pose.cov @ pose.pose_jacobian[2])
    va, vp = angle_sigma ** 2, sp ** 2
    den = va + vp - 2 * c
    if not den > 0:
        return angle_force, angle_sigma, 0.0
    w = min(max((va - c) / den, 0.0), 1.0)
    var = (1 - w) ** 2 * va + w ** 2 * vp + 2 * w * (1 - w) * c
    return angle_force + w * (fp - angle_force), math.sqrt(max(var, 0.0)), w
