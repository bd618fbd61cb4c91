"""Pseudo-rigid-body 3R model of a cantilevered catheter tip (thesis §3.2, §3.4).

A flexing section of length ``L`` is replaced by four rigid links of lengths γ0·L … γ3·L
joined by three revolute joints with torsional springs k_i = k_θi·EI/L (eqs 3.1-3.6). A rigid
ablation tip of length ``rigid_tip`` continues the last link; tip loads act at its distal end.

Frame (docs/architecture.md): origin at the base point, x along the sheath, angles counter-clockwise.
Loads: tip force (fx, fy) in N, tip moment mz in N·m. Joint angles Θ1..Θ3 in rad.

The actuation can be given two ways. As a tip moment ``mz`` (the pull wire's tension bends
every joint alike, Θ_i = Mz/k_i: eq 2.20's form), or as *rest angles* ``rest`` = Θ⁰ (..., 3):
the free configuration the actuated section takes, with the springs acting about it,
k_i·(Θ_i − Θ⁰_i) = τ_i. The second is the PRB counterpart of an intrinsic curvature: it
follows a free shape whose bend moves along the section as the wire is pulled, which no
single tip moment reproduces. A tip moment is the special case Θ⁰_i = Mz/k_i
(``moment_rest_angles``); both may be combined.

Every solver here uses one observation: given the tip angle φ and the loads, the joint
equilibria k_i·Θ_i = τ_i (eqs 3.3, 3.4) can be swept from the tip towards the base in closed
form (Θ3 first, then Θ2, then Θ1 = φ − Θ2 − Θ3), leaving one scalar residual: the
equilibrium of joint 1. The forward model solves it for φ, the sensorless inverse solves it
for the force magnitude; both by Newton with analytic derivatives, vectorised over arrays
and in plain floats for single calls.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize as _sciopt

from shared.models._check import finite_array, finite_scalar, non_negative, positive, vector

SU_GAMMA = (0.1, 0.35, 0.4, 0.15)
"""Su's characteristic radius factors γ0..γ3 (eq 3.5)."""
SU_K_THETA = (3.51, 2.99, 2.58)
"""Su's normalised spring stiffnesses k_θ1..k_θ3 (eq 3.6)."""

_MAX_ITER = 60
_STEP_PHI = 0.3        # rad: largest Newton step in tip angle
_STEP_F = 2.0          # in units of EI/L²: largest Newton step in force magnitude
_CONTINUATION_STEPS = 24
_LOAD_STEPS = 2        # proportional-loading steps of the forward model
_LOAD_STEPS_FINE = 8   # ... when the coarse steps lost the branch
_STEP_PRED = 1.0       # rad: largest predictor step of the load tracking


@dataclass(frozen=True)
class ForceEstimate:
    """Full-pose least-squares estimate of the tip force (``PRB3R.estimate_force``)."""

    fx: float
    """N, base frame."""
    fy: float
    """N, base frame."""
    residual: float
    """Weighted pose misfit at the estimate: ‖[(x−x̂)/L, (y−ŷ)/L, φ−φ̂]‖ (dimensionless)."""
    cond: float
    """Condition number of the normalised pose-to-force sensitivity at the estimate."""
    ok: bool
    """False when the pose is not explained by the model or the force is ill-determined."""
    reason: str = ""
    """Why ``ok`` is False (empty when ok)."""

    @property
    def magnitude(self) -> float:
        """|F| in N."""
        return math.hypot(self.fx, self.fy)


class PRB3R:
    """PRB 3R model of a flexing section of length ``length`` (m) and rigidity ``ei`` (N·m²).

    ``gamma`` are γ0..γ3 (sum 1), ``k_theta`` the normalised spring constants k_θ1..k_θ3,
    ``rigid_tip`` (m) a rigid link beyond the flexing section (loads act at its distal end).
    """

    def __init__(self, length: float, ei: float, gamma=SU_GAMMA, k_theta=SU_K_THETA,
                 rigid_tip: float = 0.0) -> None:
        self.length = positive("length", length)
        self.ei = positive("ei", ei)
        g = vector("gamma", gamma, 4)
        if np.any(g < 0.0):
            raise ValueError(f"gamma must be >= 0, got {g.tolist()}")
        if abs(g.sum() - 1.0) > 1e-6:
            raise ValueError(f"gamma must sum to 1 (eq 3.1), got sum {g.sum():.6g}")
        kt = vector("k_theta", k_theta, 3)
        if np.any(kt <= 0.0):
            raise ValueError(f"k_theta must be > 0, got {kt.tolist()}")
        self.rigid_tip = non_negative("rigid_tip", rigid_tip)
        self.gamma = tuple(float(v) for v in g)
        self.k_theta = tuple(float(v) for v in kt)
        L = self.length
        # link lengths (m): l0 fixed along x, l1..l3 follow joints 1..3; l3 carries the rigid tip
        self._l0 = g[0] * L
        self._l1 = g[1] * L
        self._l2 = g[2] * L
        self._l3 = g[3] * L + self.rigid_tip
        scale = self.ei / L
        self._k1, self._k2, self._k3 = (float(v) * scale for v in kt)   # N·m/rad
        self._compliance = 1.0 / self._k1 + 1.0 / self._k2 + 1.0 / self._k3
        self._f_scale = self.ei / L ** 2
        self.report = None
        """Set by ``optimize``: how the parameters were found."""

    def __repr__(self) -> str:
        return (f"PRB3R(length={self.length!r}, ei={self.ei!r}, gamma={self.gamma!r}, "
                f"k_theta={self.k_theta!r}, rigid_tip={self.rigid_tip!r})")

    @property
    def stiffness(self) -> np.ndarray:
        """Joint spring constants k1..k3 (N·m/rad)."""
        return np.array([self._k1, self._k2, self._k3])

    @property
    def link_lengths(self) -> np.ndarray:
        """l0..l3 (m); l3 includes the rigid tip."""
        return np.array([self._l0, self._l1, self._l2, self._l3])

    # ---------------------------------------------------------------- kinematics (eq 3.2)
    def pose(self, theta) -> np.ndarray:
        """Tip pose [x, y, φ] (m, m, rad) of joint angles ``theta`` (..., 3)."""
        th = finite_array("theta", theta, (3,))
        c1 = th[..., 0]
        c2 = c1 + th[..., 1]
        c3 = c2 + th[..., 2]
        x = self._l0 + self._l1 * np.cos(c1) + self._l2 * np.cos(c2) + self._l3 * np.cos(c3)
        y = self._l1 * np.sin(c1) + self._l2 * np.sin(c2) + self._l3 * np.sin(c3)
        return np.stack([x, y, c3], axis=-1)

    def joint_points(self, theta) -> np.ndarray:
        """Base, the three joints and the tip, (..., 5, 2) in m: the link polyline."""
        th = finite_array("theta", theta, (3,))
        c = np.cumsum(th, axis=-1)
        pts = np.zeros(th.shape[:-1] + (5, 2))
        pts[..., 1, 0] = self._l0
        for i, li in enumerate((self._l1, self._l2, self._l3)):
            pts[..., i + 2, 0] = pts[..., i + 1, 0] + li * np.cos(c[..., i])
            pts[..., i + 2, 1] = pts[..., i + 1, 1] + li * np.sin(c[..., i])
        return pts

    def jacobian(self, theta) -> np.ndarray:
        """∂[x, y, φ]/∂Θ (..., 3, 3): the 3R manipulator Jacobian whose transpose maps tip
        loads to joint torques (eq 3.3)."""
        th = finite_array("theta", theta, (3,))
        c = np.cumsum(th, axis=-1)
        lengths = np.array([self._l1, self._l2, self._l3])
        sx = -lengths * np.sin(c)
        cy = lengths * np.cos(c)
        # column m sums the links distal to joint m
        sx_tail = np.cumsum(sx[..., ::-1], axis=-1)[..., ::-1]
        cy_tail = np.cumsum(cy[..., ::-1], axis=-1)[..., ::-1]
        jac = np.empty(th.shape[:-1] + (3, 3))
        jac[..., 0, :] = sx_tail
        jac[..., 1, :] = cy_tail
        jac[..., 2, :] = 1.0
        return jac

    def joint_torques(self, theta, fx, fy, mz) -> np.ndarray:
        """τ = Jᵀ·[fx, fy, mz] (eq 3.3), (..., 3) in N·m."""
        jac = self.jacobian(theta)
        w = np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (fx, fy, mz))), axis=-1)
        return np.einsum("...ji,...j->...i", jac, w)

    def stability_hessian(self, theta, fx, fy) -> np.ndarray:
        """Hessian of the potential energy ∂²U/∂Θ² (..., 3, 3), N·m/rad: positive definite on
        a stable equilibrium, indefinite on a buckling branch."""
        th = finite_array("theta", theta, (3,))
        fx = np.asarray(fx, dtype=float)
        fy = np.asarray(fy, dtype=float)
        c = np.cumsum(th, axis=-1)
        b = [-li * (fy * np.sin(c[..., i]) + fx * np.cos(c[..., i]))
             for i, li in enumerate((self._l1, self._l2, self._l3))]
        return _hessian(self._k1, self._k2, self._k3, b[0], b[1], b[2], np)

    # ------------------------------------------------------------------ closed-form pieces
    def actuation_moment(self, phi_free):
        """Tip moment (N·m) that bends the unloaded tip to ``phi_free`` (rad): with only a tip
        moment every joint carries it, Θ_i = Mz/k_i, so Mz = φ / Σ 1/k_i (PRB form of eq 2.20)."""
        if np.ndim(phi_free) == 0:
            return finite_scalar("phi_free", phi_free) / self._compliance
        return finite_array("phi_free", phi_free) / self._compliance

    def free_angle(self, mz):
        """Tip angle (rad) of the unloaded tip under tip moment ``mz`` (N·m): the inverse of
        ``actuation_moment``."""
        if np.ndim(mz) == 0:
            return finite_scalar("mz", mz) * self._compliance
        return finite_array("mz", mz) * self._compliance

    def moment_rest_angles(self, phi_free) -> np.ndarray:
        """Rest angles Θ⁰ (..., 3) in rad equivalent to the tip moment that bends the free
        tip to ``phi_free`` (rad): Θ⁰_i = Mz/k_i, so ``forward(fx, fy, rest=...)`` equals
        ``forward(fx, fy, actuation_moment(phi_free))``."""
        mz = np.asarray(self.actuation_moment(phi_free), dtype=float)
        return mz[..., None] / self.stiffness

    # --------------------------------------------------------------- the tip-to-base sweep
    def _sweep(self, phi, fx, fy, mz, dphi, dfx, dfy, cos, sin, rest=(0.0, 0.0, 0.0)):
        """Joint equilibria 3 and 2 solved from the tip; returns the joint-1 residual
        r = k1·(Θ1 − Θ⁰1) − τ1, its directional derivative along (dphi, dfx, dfy), and
        Θ1..Θ3. ``rest`` = (Θ⁰1, Θ⁰2, Θ⁰3), floats or arrays broadcasting with the loads."""
        l1, l2, l3 = self._l1, self._l2, self._l3
        k1, k2, k3 = self._k1, self._k2, self._k3
        r1, r2, r3 = rest
        c, s = cos(phi), sin(phi)
        tau3 = l3 * (fy * c - fx * s) + mz
        dtau3 = l3 * (-(fy * s + fx * c) * dphi + c * dfy - s * dfx)
        th3 = tau3 / k3 + r3
        dth3 = dtau3 / k3
        c2 = phi - th3
        dc2 = dphi - dth3
        c, s = cos(c2), sin(c2)
        tau2 = tau3 + l2 * (fy * c - fx * s)
        dtau2 = dtau3 + l2 * (-(fy * s + fx * c) * dc2 + c * dfy - s * dfx)
        th2 = tau2 / k2 + r2
        dth2 = dtau2 / k2
        th1 = c2 - th2
        dth1 = dc2 - dth2
        c, s = cos(th1), sin(th1)
        tau1 = tau2 + l1 * (fy * c - fx * s)
        dtau1 = dtau2 + l1 * (-(fy * s + fx * c) * dth1 + c * dfy - s * dfx)
        return k1 * (th1 - r1) - tau1, k1 * dth1 - dtau1, th1, th2, th3

    def _stable(self, th1, th2, phi, fx, fy, cos, sin, xp_all):
        l1, l2, l3 = self._l1, self._l2, self._l3
        c2 = th1 + th2
        b1 = -l1 * (fy * sin(th1) + fx * cos(th1))
        b2 = -l2 * (fy * sin(c2) + fx * cos(c2))
        b3 = -l3 * (fy * sin(phi) + fx * cos(phi))
        m1, m2, m3 = _leading_minors(self._k1, self._k2, self._k3, b1, b2, b3)
        tol = 1e-12 * self._k1
        return xp_all((m1 > tol), (m2 > tol * self._k1), (m3 > tol * self._k1 ** 2))

    def _tip_xy(self, th1, th2, phi, cos, sin):
        c2 = th1 + th2
        x = self._l0 + self._l1 * cos(th1) + self._l2 * cos(c2) + self._l3 * cos(phi)
        y = self._l1 * sin(th1) + self._l2 * sin(c2) + self._l3 * sin(phi)
        return x, y

    # ---------------------------------------------------------------------------- statics
    def _track_phi(self, fx, fy, mz, cos, sin, clip, steps: int = 0, rest=(0.0, 0.0, 0.0)):
        """Proportional loading from the unloaded tip (load factor λ: 0 → 1 in
        ``_LOAD_STEPS`` steps), Euler predictor dφ/dλ = −(∂r/∂λ)/(∂r/∂φ) and a few Newton
        corrections per step: the branch a tip follows as the load builds up, not whichever
        equilibrium a single Newton solve happens to reach.

        Returns (φ guess at λ = 1, last predictor step, lost) where ``lost`` flags a corrector
        that travelled much further than its predictor (the coarse steps jumped branches)."""
        steps = steps or _LOAD_STEPS
        phi = mz * self._compliance + rest[0] + rest[1] + rest[2]
        dlam = 1.0 / steps
        lost = False
        pred = 0.0
        for k in range(steps):
            lam = k * dlam
            _, dr_dlam, *_ = self._sweep(phi, lam * fx, lam * fy, mz, 0.0, fx, fy, cos, sin, rest)
            _, dr_dphi, *_ = self._sweep(phi, lam * fx, lam * fy, mz, 1.0, 0.0, 0.0, cos, sin, rest)
            pred = clip(-dr_dlam / dr_dphi * dlam, -_STEP_PRED, _STEP_PRED)
            phi = phi + pred
            if k < steps - 1:
                lam1 = lam + dlam
                start = phi
                for _ in range(3):
                    r, dr, *_ = self._sweep(phi, lam1 * fx, lam1 * fy, mz, 1.0, 0.0, 0.0, cos, sin, rest)
                    phi = phi + clip(-r / dr, -_STEP_PHI, _STEP_PHI)
                lost = lost | _jumped(phi - start, pred)
        return phi, pred, lost

    def _newton_phi(self, fx, fy, mz, phi, cos, sin, rest=(0.0, 0.0, 0.0)):
        """Newton on the joint-1 residual in φ; returns (φ, converged, Θ1, Θ2, Θ3, r)."""
        if isinstance(phi, np.ndarray):
            shape = np.broadcast(fx, fy, mz, phi, *rest).shape
            fxf, fyf, mzf, *rf = (np.broadcast_to(v, shape).ravel() for v in (fx, fy, mz, *rest))

            def fn(x, sel):
                return self._sweep(x, fxf[sel], fyf[sel], mzf[sel], 1.0, 0.0, 0.0, cos, sin,
                                   tuple(v[sel] for v in rf))[:2]
            phi, converged = _newton_1d(fn, np.broadcast_to(phi, shape), _STEP_PHI, 1e-13)
            phi, converged = phi.reshape(shape), converged.reshape(shape)
        else:
            def fn(x, sel):
                return self._sweep(x, fx, fy, mz, 1.0, 0.0, 0.0, cos, sin, rest)[:2]
            phi, converged = _newton_1d(fn, phi, _STEP_PHI, 1e-13)
        r, dr, th1, th2, th3 = self._sweep(phi, fx, fy, mz, 1.0, 0.0, 0.0, cos, sin, rest)
        return phi, converged, th1, th2, th3, r

    def statics(self, fx, fy=0.0, mz=0.0, theta0=None, rest=None) -> np.ndarray:
        """Joint angles Θ (..., 3) in rad at the stable equilibrium under tip loads
        (fx, fy, mz) about the rest angles ``rest`` (..., 3) (rad, None: straight);
        ``theta0`` (..., 3) warm-starts the Newton iteration.

        Raises ValueError when the loads admit no stable equilibrium reachable from the
        unloaded shape (e.g. an axial compression beyond buckling on the straight tip)."""
        fx, fy, mz, rest = _broadcast_loads(fx, fy, mz, rest)
        phi0 = None if theta0 is None else finite_array("theta0", theta0, (3,)).sum(axis=-1)
        phi, th1, th2, th3 = self._solve_statics(fx, fy, mz, phi0, rest)
        return np.stack(np.broadcast_arrays(th1, th2, th3), axis=-1)

    def _solve_statics(self, fx, fy, mz, phi0=None, rest=(0.0, 0.0, 0.0)):
        if fx.ndim == 0 and (phi0 is None or np.ndim(phi0) == 0):
            fxs, fys, mzs = float(fx), float(fy), float(mz)
            rs = tuple(float(v) for v in rest)
            try:
                if phi0 is None:
                    guess, pred, lost = self._track_phi(fxs, fys, mzs, math.cos, math.sin, _clip_f, rest=rs)
                else:
                    guess, pred, lost = float(phi0), 0.0, False
                phi, conv, th1, th2, th3, r = self._newton_phi(fxs, fys, mzs, guess, math.cos, math.sin, rs)
                lost = lost or (phi0 is None and _jumped(phi - guess, pred))
            except ZeroDivisionError:
                conv = False
            if conv and not lost and self._stable(th1, th2, phi, fxs, fys, math.cos, math.sin, _all_f):
                return phi, th1, th2, th3
            fx, fy, mz, *ra = (np.atleast_1d(v) for v in (fx, fy, mz, *rest))
            phi, th1, th2, th3 = self._solve_statics_array(fx, fy, mz, None, tuple(ra))
            return phi[0], th1[0], th2[0], th3[0]
        return self._solve_statics_array(fx, fy, mz, phi0, rest)

    def _solve_statics_array(self, fx, fy, mz, phi0, rest=(0.0, 0.0, 0.0)):
        fx, fy, mz, *ra = np.broadcast_arrays(fx, fy, mz, *(np.asarray(v, dtype=float) for v in rest))
        rest = tuple(ra)
        with np.errstate(divide="ignore", invalid="ignore"):
            if phi0 is None:
                guess, pred, lost = self._track_phi(fx, fy, mz, np.cos, np.sin, np.clip, rest=rest)
            else:
                guess = np.broadcast_to(np.asarray(phi0, dtype=float), fx.shape).copy()
            guess = np.where(np.isfinite(guess), guess, mz * self._compliance + sum(rest))
            phi, _, th1, th2, th3, r = self._newton_phi(fx, fy, mz, guess, np.cos, np.sin, rest)
            if phi0 is None:
                # a corrector ran far beyond its predictor: the coarse steps lost the branch
                # (a fold nearby); track those loads again in fine steps
                jumped = np.broadcast_to(lost | _jumped(phi - guess, pred), fx.shape)
                if np.any(jumped):
                    idx = np.flatnonzero(jumped)
                    r_idx = tuple(v.flat[idx] for v in rest)
                    g2, _, _ = self._track_phi(fx.flat[idx], fy.flat[idx], mz.flat[idx], np.cos, np.sin,
                                               np.clip, steps=_LOAD_STEPS_FINE, rest=r_idx)
                    p2, *_ = self._newton_phi(fx.flat[idx], fy.flat[idx], mz.flat[idx], g2, np.cos, np.sin, r_idx)
                    phi = np.array(phi, dtype=float, copy=True)
                    phi.flat[idx] = p2
                    r, _, th1, th2, th3 = self._sweep(phi, fx, fy, mz, 1.0, 0.0, 0.0, np.cos, np.sin, rest)
        good = (np.abs(r) < 1e-9 * self._k1) & self._stable(th1, th2, phi, fx, fy, np.cos, np.sin, _all_a)
        if not np.all(good):
            bad = ~good
            phb, okb = self._scan_stable_roots(fx[bad], fy[bad], mz[bad], tuple(v[bad] for v in rest))
            if not np.all(okb):
                i = np.flatnonzero(bad)[np.flatnonzero(~okb)[0]]
                raise ValueError(
                    f"fx, fy: no stable equilibrium for tip loads fx={fx.flat[i]:.6g} N, "
                    f"fy={fy.flat[i]:.6g} N, mz={mz.flat[i]:.6g} N·m (buckling branch)")
            phi = phi.copy()
            phi[bad] = phb
            _, _, th1, th2, th3 = self._sweep(phi, fx, fy, mz, 1.0, 0.0, 0.0, np.cos, np.sin, rest)
        return phi, th1, th2, th3

    def _scan_stable_roots(self, fx, fy, mz, rest):
        """Fallback for loads where the tracked solution failed or is unstable: scan the
        joint-1 residual over a window of tip angles, refine every sign change with Brent's
        method, keep the stable roots and return the one of least potential energy. Two
        stable mirror-image roots of equal energy (a straight tip under pure compression)
        have no preferred branch and count as a failure."""
        phi_out = np.zeros(fx.shape)
        ok = np.zeros(fx.shape, dtype=bool)
        grid_n = 1441
        for i in range(fx.size):
            f_x, f_y, m_z = float(fx.flat[i]), float(fy.flat[i]), float(mz.flat[i])
            r_i = tuple(float(v.flat[i]) for v in rest)
            centre = m_z * self._compliance + sum(r_i)
            grid = centre + np.linspace(-2.0 * math.pi, 2.0 * math.pi, grid_n)
            r = self._sweep(grid, f_x, f_y, m_z, 1.0, 0.0, 0.0, np.cos, np.sin, r_i)[0]

            def res(p):
                return self._sweep(p, f_x, f_y, m_z, 1.0, 0.0, 0.0, math.cos, math.sin, r_i)[0]

            cands = []
            for j in np.flatnonzero(np.sign(r[:-1]) * np.sign(r[1:]) <= 0):
                try:
                    p = _sciopt.brentq(res, grid[j], grid[j + 1], xtol=1e-15, rtol=1e-15)
                except ValueError:
                    continue
                _, _, th1, th2, th3 = self._sweep(p, f_x, f_y, m_z, 1.0, 0.0, 0.0, math.cos, math.sin, r_i)
                if self._stable(th1, th2, p, f_x, f_y, math.cos, math.sin, _all_f):
                    x, y = self._tip_xy(th1, th2, p, math.cos, math.sin)
                    e1, e2, e3 = th1 - r_i[0], th2 - r_i[1], th3 - r_i[2]
                    energy = 0.5 * (self._k1 * e1 ** 2 + self._k2 * e2 ** 2 + self._k3 * e3 ** 2) \
                        - f_x * x - f_y * y - m_z * p
                    cands.append((energy, p))
            if not cands:
                continue
            cands.sort()
            if len(cands) > 1 and abs(cands[1][0] - cands[0][0]) <= 1e-9 * abs(cands[0][0]) + 1e-15 \
                    and abs(cands[1][1] - cands[0][1]) > 1e-6:
                continue                                        # symmetric buckling: ambiguous
            phi_out.flat[i] = cands[0][1]
            ok.flat[i] = True
        return phi_out, ok

    def forward(self, fx, fy=0.0, mz=0.0, rest=None) -> np.ndarray:
        """Tip pose [x, y, φ] (..., 3) in m, m, rad under tip loads fx, fy (N) and mz (N·m)
        at the distal end of the rigid tip, about the rest angles ``rest`` (..., 3) (rad,
        None: straight); broadcasts over arrays."""
        fx, fy, mz, rest = _broadcast_loads(fx, fy, mz, rest)
        phi, th1, th2, th3 = self._solve_statics(fx, fy, mz, None, rest)
        if np.ndim(phi) == 0:
            x, y = self._tip_xy(float(th1), float(th2), float(phi), math.cos, math.sin)
            return np.array([x, y, float(phi)])
        x, y = self._tip_xy(th1, th2, phi, np.cos, np.sin)
        return np.stack([x, y, phi], axis=-1)

    # ----------------------------------------------------------------- sensorless inverse
    def force_from_angle(self, phi, mz, direction, errors: str = "raise", rest=None):
        """Force magnitude (N) of a tip force along ``direction`` (rad, base frame) that turns
        the tip, bent by the actuation moment ``mz`` (N·m) about the rest angles ``rest``
        (..., 3) (rad, None: straight), to the tip angle ``phi`` (rad).

        This is the sensorless estimate of chapters 3, 4 and 6 (the PRB counterpart of
        eq 4.4). The result is signed: negative when the observed angle needs the force to
        point against ``direction`` (e.g. measurement noise around the free angle); callers
        clip as their physics demands. Broadcasts over arrays.

        Raises ValueError naming ``phi`` when no stable equilibrium with a force along
        ``direction`` produces that angle; with ``errors="nan"`` such entries become NaN.
        """
        if errors not in ("raise", "nan"):
            raise ValueError(f"errors must be 'raise' or 'nan', got {errors!r}")
        rest_arr = None if rest is None else finite_array("rest", rest, (3,))
        if np.ndim(phi) == 0 and np.ndim(mz) == 0 and np.ndim(direction) == 0 and \
                (rest_arr is None or rest_arr.ndim == 1):
            p = finite_scalar("phi", phi)
            m = finite_scalar("mz", mz)
            d = finite_scalar("direction", direction)
            rs = (0.0, 0.0, 0.0) if rest_arr is None else tuple(float(v) for v in rest_arr)
            f, ok = self._newton_force(p, m, math.cos(d), math.sin(d), math.cos, math.sin, _all_f, rs)
            if ok:
                return f
            f, ok = self._force_continuation(np.array([p]), np.array([m]), np.array([d]),
                                             tuple(np.array([v]) for v in rs))
            if ok[0]:
                return float(f[0])
            if errors == "nan":
                return math.nan
            raise ValueError(self._unreachable_message(p, m, d))
        p = finite_array("phi", phi)
        m = finite_array("mz", mz)
        d = finite_array("direction", direction)
        r = np.zeros(3) if rest_arr is None else rest_arr
        try:
            p, m, d, *rest = np.broadcast_arrays(p, m, d, r[..., 0], r[..., 1], r[..., 2])
        except ValueError:
            raise ValueError(f"phi, mz, direction, rest: shapes {p.shape}, {m.shape}, {d.shape}, {r.shape} "
                             "do not broadcast") from None
        cd, sd = np.cos(d), np.sin(d)
        f, ok = self._newton_force(p, m, cd, sd, np.cos, np.sin, _all_a, tuple(rest))
        if not np.all(ok):
            bad = ~ok
            fb, okb = self._force_continuation(p[bad], m[bad], d[bad], tuple(v[bad] for v in rest))
            f = np.array(f, dtype=float, copy=True)
            f[bad] = np.where(okb, fb, np.nan)
            if errors == "raise" and not np.all(okb):
                i = np.flatnonzero(bad)[np.flatnonzero(~okb)[0]]
                raise ValueError(self._unreachable_message(p.flat[i], m.flat[i], d.flat[i]))
        return f

    def angle_sensitivity(self, phi, mz, direction, rest=None):
        """dφ/d|F| (rad/N) at the equilibrium ``force_from_angle`` finds: how strongly the tip
        angle witnesses a force along ``direction``. Near zero (a force almost along the
        tip) the angle cannot tell the force magnitude and estimates are unreliable."""
        f = self.force_from_angle(phi, mz, direction, rest=rest)
        d = np.asarray(direction, dtype=float)
        cd, sd = np.cos(d), np.sin(d)
        r = np.zeros(3) if rest is None else np.asarray(rest, dtype=float)
        rs = (r[..., 0], r[..., 1], r[..., 2])
        _, dr_df, *_ = self._sweep(np.asarray(phi, dtype=float), f * cd, f * sd, np.asarray(mz, dtype=float),
                                   0.0, cd, sd, np.cos, np.sin, rs)
        _, dr_dphi, *_ = self._sweep(np.asarray(phi, dtype=float), f * cd, f * sd, np.asarray(mz, dtype=float),
                                     1.0, 0.0, 0.0, np.cos, np.sin, rs)
        out = -dr_df / dr_dphi
        return float(out) if np.ndim(out) == 0 else out

    def _unreachable_message(self, phi, mz, direction) -> str:
        return (f"phi: tip angle {math.degrees(phi):.4g} deg is unreachable with the actuation "
                f"moment mz={mz:.4g} N·m and a force along direction "
                f"{math.degrees(direction):.4g} deg (no stable equilibrium)")

    def _newton_force(self, phi, mz, cd, sd, cos, sin, xp_all, rest=(0.0, 0.0, 0.0)):
        """Newton on the joint-1 residual in the force magnitude, from zero force."""
        shape = None
        if isinstance(phi, np.ndarray):
            shape = phi.shape
            phi, mz, cd, sd, *rest = (np.broadcast_to(v, shape).ravel() for v in (phi, mz, cd, sd, *rest))

            def fn(x, sel):
                c, s_ = cd[sel], sd[sel]
                return self._sweep(phi[sel], x * c, x * s_, mz[sel], 0.0, c, s_, cos, sin,
                                   tuple(v[sel] for v in rest))[:2]
            f0 = np.zeros(phi.shape)
        else:
            def fn(x, sel):
                return self._sweep(phi, x * cd, x * sd, mz, 0.0, cd, sd, cos, sin, rest)[:2]
            f0 = 0.0
        f, converged = _newton_1d(fn, f0, _STEP_F * self._f_scale, 1e-13 * self._f_scale)
        fx, fy = f * cd, f * sd
        r, dr, th1, th2, th3 = self._sweep(phi, fx, fy, mz, 0.0, cd, sd, cos, sin, tuple(rest))
        ok = self._stable(th1, th2, phi, fx, fy, cos, sin, xp_all)
        if shape is None:
            return f, bool(ok and converged and abs(r) < 1e-9 * self._k1)
        ok = ok & converged & (np.abs(r) < 1e-9 * self._k1) & np.isfinite(f)
        return f.reshape(shape), ok.reshape(shape)

    def _force_continuation(self, phi, mz, direction, rest):
        """March the tip angle from the free angle to ``phi``, tracking the force on the
        stable branch; fails at a fold (the angle is then unreachable)."""
        cd, sd = np.cos(direction), np.sin(direction)
        phi_free = mz * self._compliance + rest[0] + rest[1] + rest[2]
        f = np.zeros_like(phi)
        big = _STEP_F * self._f_scale
        with np.errstate(all="ignore"):
            for lam in np.linspace(0.0, 1.0, _CONTINUATION_STEPS + 1)[1:]:
                target = phi_free + lam * (phi - phi_free)
                for _ in range(_MAX_ITER):
                    r, dr, *_ = self._sweep(target, f * cd, f * sd, mz, 0.0, cd, sd, np.cos, np.sin, rest)
                    step = np.clip(-r / dr, -big, big)
                    f = f + step
                    if np.nanmax(np.abs(step), initial=0.0) < 1e-13 * self._f_scale:
                        break
            fx, fy = f * cd, f * sd
            r, _, th1, th2, _ = self._sweep(phi, fx, fy, mz, 0.0, cd, sd, np.cos, np.sin, rest)
            ok = (np.abs(r) < 1e-9 * self._k1) & self._stable(th1, th2, phi, fx, fy, np.cos, np.sin,
                                                             _all_a) & np.isfinite(f)
        return f, ok

    # ----------------------------------------------------------- full-pose least squares
    def pose_sensitivity(self, theta, fx, fy) -> np.ndarray:
        """∂[x, y, φ]/∂[fx, fy, mz] at an equilibrium (..., 3, 3): J·H⁻¹·Jᵀ."""
        jac = self.jacobian(theta)
        hess = self.stability_hessian(theta, fx, fy)
        return jac @ np.linalg.solve(hess, np.swapaxes(jac, -1, -2))

    def estimate_force(self, pose, mz: float, *, max_residual: float = 0.02,
                       max_cond: float = 1e3, max_force: float | None = None, rest=None) -> ForceEstimate:
        """Least-squares tip force (fx, fy) that best explains a measured tip ``pose``
        [x, y, φ] (m, m, rad) given the actuation moment ``mz`` (N·m) and rest angles
        ``rest`` (3,) (rad, None: straight).

        The misfit is ‖[(x−x̂)/L, (y−ŷ)/L, φ−φ̂]‖. The estimate is flagged (``ok=False``) when
        that misfit exceeds ``max_residual`` (the model cannot explain the pose), the
        normalised sensitivity is worse conditioned than ``max_cond``, or the force hits
        ``max_force`` (N, default 50·EI/L²): such a pose is not turned into a huge force.
        """
        meas = vector("pose", pose, 3)
        mz = finite_scalar("mz", mz)
        rest = np.zeros(3) if rest is None else vector("rest", rest, 3)
        positive("max_residual", max_residual)
        positive("max_cond", max_cond)
        fmax = 50.0 * self._f_scale if max_force is None else positive("max_force", max_force)
        L, fs = self.length, self._f_scale
        scale = np.array([1.0 / L, 1.0 / L, 1.0])
        cache: dict = {}

        def solve(u):
            key = (float(u[0]), float(u[1]))
            if key not in cache:
                try:
                    th = self.statics(u[0] * fs, u[1] * fs, mz, rest=rest)
                    cache[key] = (self.pose(th), th)
                except ValueError:
                    cache[key] = (None, None)
            return cache[key]

        def residual(u):
            p, _ = solve(u)
            if p is None:
                return np.full(3, 10.0)
            return (p - meas) * scale

        def jac(u):
            p, th = solve(u)
            if p is None:
                return np.zeros((3, 2))
            sens = self.pose_sensitivity(th, u[0] * fs, u[1] * fs)[:, :2]
            return sens * fs * scale[:, None]

        # start from the force along the local normal that explains the angle alone
        u0 = np.zeros(2)
        free = self.free_angle(mz) + float(rest.sum())
        normal = meas[2] - math.pi / 2 if meas[2] >= free else meas[2] + math.pi / 2
        f0 = self.force_from_angle(meas[2], mz, normal, errors="nan", rest=rest)
        if math.isfinite(f0) and abs(f0) < fmax:
            u0 = np.array([f0 * math.cos(normal), f0 * math.sin(normal)]) / fs
        bound = fmax / fs
        u0 = np.clip(u0, -0.999 * bound, 0.999 * bound)
        sol = _sciopt.least_squares(residual, u0, jac=jac, bounds=(-bound, bound), method="trf",
                                    xtol=1e-12, ftol=1e-12, gtol=1e-12)
        fx, fy = sol.x * fs
        p, th = solve(sol.x)
        if p is None:
            return ForceEstimate(fx, fy, math.inf, math.inf, False, "no stable equilibrium")
        res = float(np.linalg.norm((p - meas) * scale))
        sv = np.linalg.svd(jac(sol.x), compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
        reason = ""
        if res > max_residual:
            reason = f"pose misfit {res:.3g} > max_residual {max_residual:.3g}"
        elif cond > max_cond:
            reason = f"condition number {cond:.3g} > max_cond {max_cond:.3g}"
        elif np.any(np.abs(sol.x) >= 0.999 * bound):
            reason = f"force reached max_force {fmax:.3g} N"
        return ForceEstimate(float(fx), float(fy), res, cond, reason == "", reason)


# ----------------------------------------------------------------------------- helpers
def _hessian(k1, k2, k3, b1, b2, b3, xp):
    h = xp.zeros(np.shape(b1) + (3, 3))
    s23 = b2 + b3
    h[..., 0, 0] = k1 - (b1 + s23)
    h[..., 1, 1] = k2 - s23
    h[..., 2, 2] = k3 - b3
    h[..., 0, 1] = h[..., 1, 0] = -s23
    h[..., 0, 2] = h[..., 2, 0] = -b3
    h[..., 1, 2] = h[..., 2, 1] = -b3
    return h


def _leading_minors(k1, k2, k3, b1, b2, b3):
    s23 = b2 + b3
    h11 = k1 - (b1 + s23)
    h22 = k2 - s23
    h33 = k3 - b3
    h12 = -s23
    h13 = h23 = -b3
    m2 = h11 * h22 - h12 * h12
    m3 = h11 * (h22 * h33 - h23 * h23) - h12 * (h12 * h33 - h23 * h13) + h13 * (h12 * h23 - h22 * h13)
    return h11, m2, m3


def _broadcast_loads(fx, fy, mz, rest=None):
    """(fx, fy, mz, (Θ⁰1, Θ⁰2, Θ⁰3)) broadcast to one shape: 0-d arrays and floats when
    everything is a scalar (and ``rest`` one (3,) vector), arrays otherwise."""
    r = None if rest is None else finite_array("rest", rest, (3,))
    if np.ndim(fx) == 0 and np.ndim(fy) == 0 and np.ndim(mz) == 0 and (r is None or r.ndim == 1):
        return (np.asarray(finite_scalar("fx", fx)), np.asarray(finite_scalar("fy", fy)),
                np.asarray(finite_scalar("mz", mz)),
                (0.0, 0.0, 0.0) if r is None else tuple(float(v) for v in r))
    fx = finite_array("fx", fx)
    fy = finite_array("fy", fy)
    mz = finite_array("mz", mz)
    r = np.zeros(3) if r is None else r
    try:
        fx, fy, mz, *rs = (np.array(v) for v in np.broadcast_arrays(fx, fy, mz, r[..., 0], r[..., 1], r[..., 2]))
    except ValueError:
        raise ValueError(f"fx, fy, mz, rest: shapes {fx.shape}, {fy.shape}, {mz.shape}, {r.shape} "
                         "do not broadcast") from None
    return fx, fy, mz, tuple(rs)


def _newton_1d(fn, x0, limit: float, tol: float):
    """Newton's method with a step limit, on a float or elementwise on an array.

    ``fn(x, sel)`` returns (r, dr/dx) at ``x`` for the flat positions ``sel`` of the batch
    (ignored for a float). Converged entries leave the iteration, so a few slow ones do not
    cost a whole batch. Returns (x, converged)."""
    if not isinstance(x0, np.ndarray):
        x = x0
        try:
            for _ in range(_MAX_ITER):
                r, dr = fn(x, None)
                step = _clip_f(-r / dr, -limit, limit)
                x = x + step
                if abs(step) < tol:
                    return x, True
        except ZeroDivisionError:
            pass
        return x, False
    x = np.array(x0, dtype=float).ravel()
    active = np.arange(x.size)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_MAX_ITER):
            if active.size == 0:
                break
            r, dr = fn(x[active], active)
            step = np.clip(-r / dr, -limit, limit)
            x[active] += step
            active = active[~(np.abs(step) < tol)]
    converged = np.ones(x.size, dtype=bool)
    converged[active] = False
    return x, converged


def _jumped(correction, predicted):
    """A corrector moving further than half its predictor step plus 0.1 rad left the branch."""
    return abs(correction) > 0.5 * abs(predicted) + 0.1


def _clip_f(v, lo, hi):
    return lo if v < lo else hi if v > hi else v


def _all_f(*conds):
    return all(bool(c) for c in conds)


def _all_a(*conds):
    out = conds[0]
    for c in conds[1:]:
        out = out & c
    return out


# the §3.4 parameter search lives in its own module; its names are part of this one's API
from shared.models.prb3r_search import OptimizeReport, inverse_kinematics, optimize  # noqa: E402

__all__ = ["SU_GAMMA", "SU_K_THETA", "PRB3R", "ForceEstimate", "OptimizeReport", "optimize",
           "inverse_kinematics"]
