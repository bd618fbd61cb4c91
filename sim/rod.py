"""Discretised planar elastic rod: the ground-truth catheter shape.

The flexing section (length ``L``) is cut into ``N`` straight segments of length ``h = L/N``
whose orientations θ_1..θ_N (rad, from +x) are the unknowns. Bending lives at the joints:
joint 0 between the body in the sheath (angle ψ) and θ_1 sits at s = 0 and spans a half cell,
joints 1..N-1 between neighbouring segments span a full cell, joint N between θ_N and the
rigid ablation tip (angle θ_t, length ``l_t``) spans the last half cell. With joint
stiffness k_j = EI / (dual-cell length) and the joint rest angle α_j = ∫ κ₀ ds over that cell,
the stored energy

    E = ½ k_δ (δ − δ₀)² + ½ k_ψ ψ² + Σ_j ½ k_j (c_{j+1} − c_j − α_j)²,      c = [ψ, θ_1..θ_N, θ_t]

is the midpoint-rule discretisation of ½∫EI(θ' − κ₀)² ds and converges to the elastica at
O(h²). The base is compliant: the body may rotate in the sheath (spring k_ψ on ψ) and slip
along it (spring k_δ on the axial offset δ of the base point, rest position δ₀ set by the
actuation chain's shaft shortening); ``None`` clamps either.

Loads act at the distal end of the rigid tip P = (δ, 0) + Σ h t(θ_i) + l_t t(θ_t): a force
that may depend on P (contact) and a moment; optionally a second position-dependent force acts
at the proximal end of the rigid tip Q = P − l_t t(θ_t) (the side of the tip lying on the
tissue), entering the residual and Hessian like the first with Q's Jacobian. Equilibrium ∇E − Jᵀ F − M e_t = 0 is solved by
Newton with the analytic Hessian

    H = H_bend + diag(ℓ_c F·t(c_c)) − Jᵀ (∂F/∂P) J,

where H_bend is constant and tridiagonal, J = ∂P/∂q, ℓ the link lengths. A warm start from
the previous solution needs 1-3 iterations. With no load the solution is the rest shape
c_{j+1} = c_j + α_j, given in closed form by :func:`Rod.free_angles`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

LoadFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""Tip load: P (2,) → (force F (2,) N on the rod, ∂F/∂P (2×2) N/m)."""


@dataclass(frozen=True)
class RodSolution:
    """A static equilibrium."""

    q: np.ndarray
    """Unknowns [δ (m), ψ, θ_1..θ_N, θ_t (rad)]."""
    tip: np.ndarray
    """Distal end of the rigid tip [x, y, phi] (m, m, rad)."""
    force: np.ndarray
    """Tip force on the rod at equilibrium, N."""
    iterations: int
    converged: bool
    side_force: np.ndarray | None = None
    """Force on the rod at the proximal end of the rigid tip (with a ``side_load``), N."""


class Rod:
    """Planar discrete elastic rod with a rigid distal link and a compliant base (SI units)."""

    def __init__(self, length: float, ei: float | np.ndarray, segments: int, tip_length: float = 0.0,
                 base_rot_stiffness: float | None = None, base_slip_stiffness: float | None = None) -> None:
        if not length > 0 or segments < 1 or tip_length < 0:
            raise ValueError("Rod needs length > 0, segments >= 1, tip_length >= 0")
        self.length = float(length)
        self.n = int(segments)
        self.h = self.length / self.n
        self.tip_length = float(tip_length)
        self.s_joint = np.arange(self.n + 1) * self.h
        """Arc length of each joint, m (joint 0 at the base, joint N at the rigid tip)."""
        ei_j = np.broadcast_to(np.asarray(ei, dtype=float), (self.n + 1,)) if np.ndim(ei) == 0 \
            else np.asarray(ei, dtype=float)
        if ei_j.shape != (self.n + 1,) or np.any(ei_j <= 0):
            raise ValueError("ei must be positive: a scalar or one value per joint (segments + 1)")
        cell = np.full(self.n + 1, self.h)
        cell[0] = cell[-1] = 0.5 * self.h
        self.cell = cell
        """Dual-cell length of each joint, m."""
        self.k_joint = ei_j / cell
        nc = self.n + 2                                      # chain c = [psi, theta_1..N, theta_t]
        d = np.zeros((self.n + 1, nc))
        d[np.arange(self.n + 1), np.arange(self.n + 1)] = -1.0
        d[np.arange(self.n + 1), np.arange(1, self.n + 2)] = 1.0
        self._D = d
        h0 = np.zeros((nc + 1, nc + 1))                      # q = [delta, c]
        h0[1:, 1:] = d.T @ (self.k_joint[:, None] * d)
        self.clamped_rotation = base_rot_stiffness is None
        self.clamped_slip = base_slip_stiffness is None
        if not self.clamped_slip:
            h0[0, 0] += float(base_slip_stiffness)
        if not self.clamped_rotation:
            h0[1, 1] += float(base_rot_stiffness)
        free = np.ones(nc + 1, dtype=bool)
        free[0] = not self.clamped_slip
        free[1] = not self.clamped_rotation
        self._free = np.flatnonzero(free)
        self.k_slip = 0.0 if self.clamped_slip else float(base_slip_stiffness)
        self.k_rot = 0.0 if self.clamped_rotation else float(base_rot_stiffness)
        # −F·∂²P/∂c² is diagonal in the chain c = q[1:]; where those entries sit among the free ones
        self._diag_sel = free[1:]
        self._diag_rows = np.searchsorted(self._free, np.flatnonzero(free[1:]) + 1)
        self._H0f = h0[np.ix_(self._free, self._free)]
        self._H0 = h0
        ell = np.full(nc, self.h)
        ell[0] = 0.0
        ell[-1] = self.tip_length
        self._ell = ell
        self.size = nc + 1

    # ---- shapes -------------------------------------------------------------------------
    def free_angles(self, alpha: np.ndarray, slip0: np.ndarray | float = 0.0) -> np.ndarray:
        """Unloaded equilibrium q for joint rest angles ``alpha`` (…, N+1) and base slip rest
        position ``slip0`` (m, ignored when the slip is clamped); broadcasts."""
        a = np.asarray(alpha, dtype=float)
        q = np.zeros(a.shape[:-1] + (self.size,))
        q[..., 2:] = np.cumsum(a, axis=-1)
        if not self.clamped_slip:
            q[..., 0] = slip0
        return q

    def tip_pose(self, q: np.ndarray) -> np.ndarray:
        """[x, y, phi] of the distal end of the rigid tip for unknowns q (…, size)."""
        if q.ndim == 1:
            c = q[1:]
            return np.array([q[0] + self._ell @ np.cos(c), self._ell @ np.sin(c), q[-1]])
        c = q[..., 1:]
        x = q[..., 0] + np.sum(self._ell * np.cos(c), axis=-1)
        y = np.sum(self._ell * np.sin(c), axis=-1)
        return np.stack([x, y, q[..., -1]], axis=-1)

    def centerline(self, q: np.ndarray) -> np.ndarray:
        """Nodes (N+2)×2, m: base point, segment ends, distal end of the rigid tip (base frame)."""
        c = q[1:]
        pts = np.zeros((self.n + 2, 2))
        pts[0, 0] = q[0]
        pts[1:, 0] = q[0] + np.cumsum(self._ell[1:] * np.cos(c[1:]))
        pts[1:, 1] = np.cumsum(self._ell[1:] * np.sin(c[1:]))
        return pts

    def point_on_tip(self, q: np.ndarray, offset: np.ndarray | float) -> np.ndarray:
        """Points at ``offset`` (m) from the proximal end of the rigid tip along it (…×2)."""
        c = q[..., 1:]
        end_x = q[..., 0] + np.sum(self._ell[:-1] * np.cos(c[..., :-1]), axis=-1)
        end_y = np.sum(self._ell[:-1] * np.sin(c[..., :-1]), axis=-1)
        off = np.asarray(offset, dtype=float)
        th = q[..., -1]
        return np.stack([end_x[..., None] + off * np.cos(th)[..., None],
                         end_y[..., None] + off * np.sin(th)[..., None]], axis=-1)

    # ---- statics ------------------------------------------------------------------------
    def energy(self, q: np.ndarray, alpha: np.ndarray, slip0: float = 0.0) -> float:
        """Stored elastic energy, J."""
        r = self._D @ q[1:] - alpha
        e = 0.5 * float(np.sum(self.k_joint * r * r))
        return e + 0.5 * self.k_slip * (q[0] - slip0) ** 2 + 0.5 * self.k_rot * q[1] ** 2

    def solve(self, alpha: np.ndarray, load: LoadFn | None = None, moment: float = 0.0,
              q0: np.ndarray | None = None, slip0: float = 0.0, tol: float = 1e-10, max_iter: int = 30,
              max_step: float = 0.3, step_tol: float = 1e-9, line_search: bool = False,
              side_load: LoadFn | None = None) -> RodSolution:
        """Static equilibrium for joint rest angles ``alpha`` (N+1, rad), a tip load (force
        function of the tip point, see :data:`LoadFn`) and a tip moment (N·m), warm-started
        from ``q0`` (default: the unloaded shape). ``slip0``: rest position of the base slip
        spring, m. Stops when max |residual| < ``tol`` (N·m or N) or a Newton step is below
        ``step_tol`` (rad or m). ``line_search``: damped Newton, each step backtracked until
        the squared residual falls (Armijo), for solves the plain iteration does not finish
        (a contact switching between stick and slip); convergence is then judged on the
        residual alone. ``side_load``: a force function of the proximal end of the rigid tip
        Q (:meth:`tip_base`), like ``load`` of P."""
        if line_search:
            return self._solve_damped(alpha, load, moment, q0, slip0, tol, max_iter, max_step, side_load)
        b, q = self._start(alpha, slip0, q0)
        free = self._free
        ell = self._ell
        res_norm_prev = np.inf
        force = np.zeros(2)
        it = 0
        converged = False
        for it in range(1, max_iter + 1):
            r, hess, force = self._residual(q, b, load, moment, ell, want_hessian=True, side_load=side_load)
            rf = r[free]
            res_norm = float(np.abs(rf).max())
            if res_norm < tol:
                converged = True
                it -= 1
                break
            dq = np.linalg.solve(hess, -rf)
            big = float(np.max(np.abs(dq[1:]))) if dq.size > 1 else 0.0
            if big > max_step:
                dq *= max_step / big
            if res_norm > res_norm_prev and (load is not None or side_load is not None):
                dq *= 0.5                                     # damped when contact switching oscillates
            q[free] += dq
            res_norm_prev = res_norm
            if float(np.abs(dq).max()) < step_tol:
                converged = True                              # quadratic convergence: residual ~ step²
                break
        return self._solution(q, load, side_load, force, it, converged)

    def _start(self, alpha: np.ndarray, slip0: float, q0: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The constant part b of the residual (the wire's rest angles and the sheath slip
        spring's rest point) and the first iterate (``q0``, else the free shape), clamped."""
        alpha = np.asarray(alpha, dtype=float)
        b = np.zeros(self.size)
        b[1:] = self._D.T @ (self.k_joint * alpha)
        b[0] = self.k_slip * slip0
        q = self.free_angles(alpha, slip0) if q0 is None else np.array(q0, dtype=float)
        if self.clamped_slip:
            q[0] = 0.0
        if self.clamped_rotation:
            q[1] = 0.0
        return b, q

    def _solution(self, q: np.ndarray, load: LoadFn | None, side_load: LoadFn | None, force: np.ndarray,
                  it: int, converged: bool) -> RodSolution:
        tip = self.tip_pose(q)
        if load is not None:
            force = load(tip[:2])[0]
        side = side_load(self.tip_base(q))[0] if side_load is not None else None
        return RodSolution(q=q, tip=tip, force=force, iterations=it, converged=converged, side_force=side)

    def _solve_damped(self, alpha: np.ndarray, load: LoadFn | None, moment: float, q0: np.ndarray | None,
                      slip0: float, tol: float, max_iter: int, max_step: float,
                      side_load: LoadFn | None = None) -> RodSolution:
        """:meth:`solve` with a backtracking line search on ½|r|² (see ``line_search``)."""
        b, q = self._start(alpha, slip0, q0)
        free, ell = self._free, self._ell
        r, hess, force = self._residual(q, b, load, moment, ell, want_hessian=True, side_load=side_load)
        rf = r[free]
        merit = float(rf @ rf)
        converged = float(np.abs(rf).max()) < tol
        it = 0
        while not converged and it < max_iter:
            it += 1
            dq = np.linalg.solve(hess, -rf)
            big = float(np.max(np.abs(dq[1:]))) if dq.size > 1 else 0.0
            if big > max_step:
                dq *= max_step / big
            lam = 1.0
            while True:
                trial = q.copy()
                trial[free] += lam * dq
                r_t, h_t, f_t = self._residual(trial, b, load, moment, ell, want_hessian=True, side_load=side_load)
                m_t = float(r_t[free] @ r_t[free])
                if m_t <= (1.0 - 1e-4 * lam) * merit or lam < 0.01:
                    break
                lam *= 0.5
            q, rf, hess, force, merit = trial, r_t[free], h_t, f_t, m_t
            converged = float(np.abs(rf).max()) < tol
        return self._solution(q, load, side_load, force, it, converged)

    def tip_base(self, q: np.ndarray) -> np.ndarray:
        """Proximal end Q of the rigid tip (2,), m (the joint between the section and the tip)."""
        c = q[1:-1]
        ell = self._ell[:-1]
        return np.array([q[0] + ell @ np.cos(c), ell @ np.sin(c)])

    def _point_load(self, r: np.ndarray, hess: np.ndarray, ell: np.ndarray, cs: np.ndarray, sn: np.ndarray,
                    force: np.ndarray, dfdp: np.ndarray, want_hessian: bool) -> tuple[np.ndarray, np.ndarray]:
        """A force ``force`` (N) with stiffness ∂F/∂X ``dfdp`` at the chain point X = (q₀ + Σ ℓ·cos,
        Σ ℓ·sin) (lever arms ``ell``) added to the residual and its Hessian: r −= Jᵀ F,
        H −= Jᵀ (∂F/∂X) J plus F's geometric stiffness on the diagonal."""
        jac = np.empty((2, self.size))
        jac[0, 0], jac[1, 0] = 1.0, 0.0
        jac[0, 1:] = -ell * sn
        jac[1, 1:] = ell * cs
        r = r - jac.T @ force
        if want_hessian:
            jf = jac[:, self._free]
            hess = hess - jf.T @ (dfdp @ jf)
            hess[self._diag_rows, self._diag_rows] += (ell * (force[0] * cs + force[1] * sn))[self._diag_sel]
        return r, hess

    def _residual(self, q: np.ndarray, b: np.ndarray, load: LoadFn | None, moment: float,
                  ell: np.ndarray, want_hessian: bool,
                  side_load: LoadFn | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = q[1:]
        cs, sn = np.cos(c), np.sin(c)
        r = self._H0 @ q - b
        r[-1] -= moment
        force = np.zeros(2)
        hess = self._H0f
        if load is not None:
            force, dfdp = load(np.array([q[0] + ell @ cs, ell @ sn]))
            r, hess = self._point_load(r, hess, ell, cs, sn, force, dfdp, want_hessian)
        if side_load is not None:
            ell_q = ell.copy()
            ell_q[-1] = 0.0                                   # Q: the chain without the rigid tip
            fq, dfq = side_load(np.array([q[0] + ell_q @ cs, ell_q @ sn]))
            if fq[0] != 0.0 or fq[1] != 0.0 or dfq.any():
                r, hess = self._point_load(r, hess, ell_q, cs, sn, fq, dfq, want_hessian)
        return r, hess, force


def dead_load(fx: float = 0.0, fy: float = 0.0) -> LoadFn:
    """A constant tip force (N) in the base frame."""
    f = np.array([fx, fy], dtype=float)
    zero = np.zeros((2, 2))
    return lambda p: (f, zero)


__all__ = ["Rod", "RodSolution", "LoadFn", "dead_load"]
