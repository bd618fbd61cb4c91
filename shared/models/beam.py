"""Exact large-deflection cantilever (thesis §2.3.1-2.3.2, eqs 2.4-2.20, 4.4).

An inextensible Euler-Bernoulli beam of length L and rigidity EI, clamped at the base point
along +x, with an initial (stress-free) curvature κ0 and dead tip loads fx, fy (N) and mz
(N·m) applied at the distal end of an optional rigid tip of length ``rigid_tip`` (m).

With EI·(φ' − κ0) = M (eq 2.4) and the moment of the tip loads, the slope φ(s) obeys

    EI·φ'' = fx·sin φ − fy·cos φ = |F|·sin(φ − Θ_F)          (eq 2.9, frame of docs/architecture.md)
    φ(0) = 0,   EI·φ'(L) = EI·κ0 + mz + rigid_tip·|F|·sin(Θ_F − φ(L))      (eq 2.12)

and x' = cos φ, y' = sin φ. Eqs 2.15-2.18 are the first integral of this problem; they hold
only while φ is monotone along the beam, which a pre-bent catheter pushed back by a wall
violates, so the boundary-value problem is solved directly instead: Chebyshev collocation
on Gauss-Lobatto nodes with Newton's method (spectral accuracy, ~0.3 ms a solve). The
solution found is checked for stability with the Jacobi equation of the second variation;
unstable (buckling-branch) solutions are never returned.

The two ways of modelling pull-wire bending (§2.3.2) are both available: an initially
curved beam (``kappa0 = Φ/L``) and the equivalent tip moment of eq 2.20 (``mz = EI·Φ/L``,
``moment_for_angle``). For a uniform beam they give identical shapes, since only
κ0 + mz/EI enters the boundary condition (eq 2.12).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import chebyshev as C

from shared.models._check import finite_scalar, non_negative, positive

DEFAULT_NODES = 24
_MAX_ITER = 60
_MAX_STEP = 0.5              # rad: Newton steps in φ are limited to this
_TOL = 1e-12


@lru_cache(maxsize=8)
def _spectral(n: int):
    """Nodes s ∈ [0, 1] (ascending Gauss-Lobatto), d/ds, d²/ds², ∫_0^s, and V⁻¹."""
    t = -np.cos(np.pi * np.arange(n) / (n - 1))           # ascending on [-1, 1]
    eye = np.eye(n)
    V = C.chebvander(t, n - 1)
    Vinv = np.linalg.inv(V)
    Dcoef = np.column_stack([np.pad(C.chebder(eye[k]), (0, 1)) for k in range(n)])  # n×n
    Icoef = np.column_stack([C.chebint(eye[k], lbnd=-1.0) for k in range(n)])        # (n+1)×n
    D = 2.0 * V @ Dcoef @ Vinv                            # ds = dt/2
    Q = 0.5 * C.chebvander(t, n) @ Icoef @ Vinv
    s = 0.5 * (t + 1.0)
    return s, D, D @ D, Q, Vinv


@dataclass(frozen=True)
class BeamSolution:
    """The equilibrium shape. Arrays are on the collocation nodes, s ascending from the base."""

    length: float
    s: np.ndarray
    """Arc length of the nodes, m."""
    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    """Slope angle, rad."""
    tip: np.ndarray
    """[x, y, φ] at the distal end of the rigid tip (m, m, rad)."""
    force: float
    """|F| in N (the input magnitude, or the solved one for the inverse)."""
    direction: float
    """Θ_F, rad."""
    iterations: int
    coeffs: np.ndarray
    """Chebyshev coefficients of φ on t = 2s/L − 1."""

    def slope(self, s) -> np.ndarray:
        """φ (rad) at arc lengths ``s`` (m), spectral interpolation."""
        return C.chebval(2.0 * np.asarray(s, dtype=float) / self.length - 1.0, self.coeffs)

    def curvature(self, s) -> np.ndarray:
        """dφ/ds (1/m) at arc lengths ``s`` (m)."""
        return C.chebval(2.0 * np.asarray(s, dtype=float) / self.length - 1.0,
                         C.chebder(self.coeffs)) * 2.0 / self.length

    def shape(self, n: int = 101) -> np.ndarray:
        """(n, 2) centreline points (m) of the flexing section, evenly spaced in arc length."""
        s = np.linspace(0.0, self.length, n)
        u = 2.0 * s / self.length - 1.0
        phi_nodes = self.phi
        # positions by spectral integration of cos φ and sin φ through their interpolants
        cx = C.chebint(_coeffs(np.cos(phi_nodes)), lbnd=-1.0)
        cy = C.chebint(_coeffs(np.sin(phi_nodes)), lbnd=-1.0)
        half = 0.5 * self.length
        return np.column_stack([half * C.chebval(u, cx), half * C.chebval(u, cy)])


def _coeffs(values: np.ndarray) -> np.ndarray:
    return _spectral(values.size)[4] @ values


def moment_for_angle(phi_free: float, length: float, ei: float) -> float:
    """Tip moment (N·m) bending the unloaded beam to ``phi_free`` (rad): eq 2.20, M = EI·Φ/L."""
    return positive("ei", ei) * finite_scalar("phi_free", phi_free) / positive("length", length)


def _check_loads(length, ei, fx, fy, mz, kappa0, rigid_tip, n_nodes):
    L = positive("length", length)
    EI = positive("ei", ei)
    fx = finite_scalar("fx", fx)
    fy = finite_scalar("fy", fy)
    mz = finite_scalar("mz", mz)
    kappa0 = finite_scalar("kappa0", kappa0)
    rt = non_negative("rigid_tip", rigid_tip)
    if not isinstance(n_nodes, int) or n_nodes < 8:
        raise ValueError(f"n_nodes must be an int >= 8, got {n_nodes!r}")
    return L, EI, fx, fy, mz, kappa0, rt


class _Problem:
    """The nondimensional BVP on s̄ ∈ [0, 1]: φ'' = f·sin(φ − θ), φ(0) = 0,
    φ'(1) = k_end + λ·f·sin(θ − φ(1)), with f = |F|L²/EI, k_end = κ0·L + mz·L/EI, λ = rigid_tip/L."""

    def __init__(self, n: int, k_end: float, lam: float, theta: float):
        self.s, self.D, self.D2, self.Q, _ = _spectral(n)
        self.n = n
        self.k_end = k_end
        self.lam = lam
        self.theta = theta

    def residual(self, phi, f):
        r = self.D2 @ phi - f * np.sin(phi - self.theta)
        r[0] = phi[0]
        r[-1] = self.D[-1] @ phi - self.k_end - self.lam * f * math.sin(self.theta - phi[-1])
        return r

    def jacobian(self, phi, f):
        J = self.D2 - np.diag(f * np.cos(phi - self.theta))
        J[0] = 0.0
        J[0, 0] = 1.0
        J[-1] = self.D[-1]
        J[-1, -1] += self.lam * f * math.cos(self.theta - phi[-1])
        return J

    def d_residual_df(self, phi):
        col = -np.sin(phi - self.theta)
        col[0] = 0.0
        col[-1] = -self.lam * math.sin(self.theta - phi[-1])
        return col

    def newton(self, phi, f):
        for it in range(1, _MAX_ITER + 1):
            step = np.linalg.solve(self.jacobian(phi, f), -self.residual(phi, f))
            big = np.max(np.abs(step))
            if big > _MAX_STEP:
                step *= _MAX_STEP / big
            phi = phi + step
            if big < _TOL:
                return phi, it
        return phi, -1

    def energy(self, phi, f) -> float:
        """Potential energy in units of EI/L (κ0 and mz enter only through k_end)."""
        w = self.Q[-1]                                     # Clenshaw-Curtis weights on [0, 1]
        dphi = self.D @ phi
        return float(0.5 * w @ dphi ** 2 - self.k_end * phi[-1] - f * (w @ np.cos(phi - self.theta))
                     - self.lam * f * math.cos(phi[-1] - self.theta))

    def stable(self, phi, f) -> bool:
        """Second variation positive definite: the Jacobi field h'' = f·cos(φ−θ)·h with h(0) = 0,
        h'(0) = 1 stays positive on (0, 1] and h'(1) + λ·f·cos(φ(1)−θ)·h(1) > 0."""
        if f == 0.0:
            return True
        A = self.D2 - np.diag(f * np.cos(phi - self.theta))
        b = np.zeros(self.n)
        A[0] = 0.0
        A[0, 0] = 1.0                        # h(0) = 0
        A[-1] = self.D[0]                    # h'(0) = 1
        b[-1] = 1.0
        h = np.linalg.solve(A, b)
        # check on a fine grid, not only the nodes
        fine = C.chebval(np.linspace(-1.0, 1.0, 4 * self.n)[1:], _coeffs(h))
        if np.any(fine <= 0.0):
            return False
        dh1 = self.D[-1] @ h
        return bool(dh1 + self.lam * f * math.cos(phi[-1] - self.theta) * h[-1] > 0.0)


def _finish(prob: _Problem, phi, f_dimless, L, EI, rt, iterations) -> BeamSolution:
    xs = prob.Q @ np.cos(phi)
    ys = prob.Q @ np.sin(phi)
    tip = np.array([L * xs[-1] + rt * math.cos(phi[-1]), L * ys[-1] + rt * math.sin(phi[-1]), phi[-1]])
    return BeamSolution(length=L, s=L * prob.s, x=L * xs, y=L * ys, phi=phi.copy(), tip=tip,
                        force=f_dimless * EI / L ** 2, direction=prob.theta, iterations=iterations,
                        coeffs=_coeffs(phi))


def solve(length: float, ei: float, fx: float = 0.0, fy: float = 0.0, mz: float = 0.0,
          kappa0: float = 0.0, rigid_tip: float = 0.0, n_nodes: int = DEFAULT_NODES) -> BeamSolution:
    """Equilibrium of the cantilever under tip loads (forward model): the whole shape.

    Raises ValueError when no stable equilibrium is found from the unloaded shape by load
    stepping (e.g. axial compression of a straight beam beyond buckling, where the branch
    is ambiguous)."""
    L, EI, fx, fy, mz, kappa0, rt = _check_loads(length, ei, fx, fy, mz, kappa0, rigid_tip, n_nodes)
    F = math.hypot(fx, fy)
    theta = math.atan2(fy, fx) if F > 0 else 0.0
    f = F * L * L / EI
    prob = _Problem(n_nodes, kappa0 * L + mz * L / EI, rt / L, theta)
    phi_unloaded = prob.k_end * prob.s
    if f == 0.0:
        return _finish(prob, phi_unloaded, 0.0, L, EI, rt, 0)
    phi, it = prob.newton(phi_unloaded, f)
    if it > 0 and prob.stable(phi, f):
        return _finish(prob, phi, f, L, EI, rt, it)
    # load stepping from the unloaded shape, finer until it holds
    for steps in (8, 32, 128):
        phi, total = phi_unloaded, 0
        for lam in np.linspace(0.0, 1.0, steps + 1)[1:]:
            phi, it = prob.newton(phi, lam * f)
            if it < 0:
                break
            total += it
        if it > 0 and prob.stable(phi, f):
            return _finish(prob, phi, f, L, EI, rt, total)
    # past a bifurcation the tracked branch is unstable: push it along the buckling mode
    # both ways and keep the stable equilibrium of least energy
    cands = []
    if it > 0:
        mode = np.sin(0.5 * np.pi * prob.s)
        for amp in (0.3, 1.0, 2.0):
            for sign in (1.0, -1.0):
                trial, it2 = prob.newton(phi + sign * amp * mode, f)
                if it2 > 0 and prob.stable(trial, f):
                    cands.append((prob.energy(trial, f), trial))
    if cands:
        cands.sort(key=lambda c: c[0])
        e0, best = cands[0]
        rivals = [c for c in cands[1:] if abs(c[0] - e0) <= 1e-9 * max(1.0, abs(e0))
                  and np.max(np.abs(c[1] - best)) > 1e-6]
        if not rivals:
            return _finish(prob, best, f, L, EI, rt, total)
    raise ValueError(f"fx, fy: no stable equilibrium reached for fx={fx:.6g} N, fy={fy:.6g} N, "
                     f"mz={mz:.6g} N·m (buckling branch, or a symmetric post-buckling with no "
                     "preferred side)")


def tip_pose(length: float, ei: float, fx: float = 0.0, fy: float = 0.0, mz: float = 0.0,
             kappa0: float = 0.0, rigid_tip: float = 0.0) -> np.ndarray:
    """Tip pose [x, y, φ] (m, m, rad) of the loaded cantilever (distal end of the rigid tip)."""
    return solve(length, ei, fx, fy, mz, kappa0, rigid_tip).tip


def bent_tip_pose(length: float, ei: float, phi_free: float, fx: float = 0.0, fy: float = 0.0,
                  approach: str = "moment", rigid_tip: float = 0.0) -> np.ndarray:
    """Tip pose of a catheter pre-bent to ``phi_free`` (rad) by its pull wire, then loaded,
    with either ``approach`` of §2.3.2: ``"curvature"`` (initially curved beam, κ0 = Φ/L) or
    ``"moment"`` (tip moment of eq 2.20)."""
    phi_free = finite_scalar("phi_free", phi_free)
    if approach == "curvature":
        return tip_pose(length, ei, fx, fy, 0.0, phi_free / positive("length", length), rigid_tip)
    if approach == "moment":
        return tip_pose(length, ei, fx, fy, moment_for_angle(phi_free, length, ei), 0.0, rigid_tip)
    raise ValueError(f"approach must be 'curvature' or 'moment', got {approach!r}")


def solve_force(phi: float, length: float, ei: float, direction: float, mz: float = 0.0,
                kappa0: float = 0.0, rigid_tip: float = 0.0, n_nodes: int = DEFAULT_NODES) -> BeamSolution:
    """Inverse model (eq 4.4 without its monotone-slope restriction): the equilibrium whose
    tip angle is ``phi`` (rad) under a tip force along ``direction`` (rad) plus ``mz`` and
    ``kappa0``. ``solution.force`` is the signed magnitude (negative: the force points
    against ``direction``).

    Raises ValueError naming ``phi`` when the angle is reached by no stable equilibrium
    connected to the unloaded shape (out of range, or only on a buckling branch)."""
    L, EI, _, _, mz, kappa0, rt = _check_loads(length, ei, 0.0, 0.0, mz, kappa0, rigid_tip, n_nodes)
    phi_t = finite_scalar("phi", phi)
    theta = finite_scalar("direction", direction)
    prob = _Problem(n_nodes, kappa0 * L + mz * L / EI, rt / L, theta)
    n = prob.n

    def newton(phi_nodes, f, target):
        for it in range(1, _MAX_ITER + 1):
            J = np.zeros((n + 1, n + 1))
            J[:n, :n] = prob.jacobian(phi_nodes, f)
            J[:n, n] = prob.d_residual_df(phi_nodes)
            J[n, n - 1] = 1.0
            r = np.append(prob.residual(phi_nodes, f), phi_nodes[-1] - target)
            step = np.linalg.solve(J, -r)
            big = np.max(np.abs(step[:n]))
            scale = min(1.0, _MAX_STEP / big) if big > 0 else 1.0
            phi_nodes = phi_nodes + scale * step[:n]
            f = f + scale * step[n]
            if max(big, abs(step[n]) / (1.0 + abs(f))) < _TOL:
                return phi_nodes, f, it
        return phi_nodes, f, -1

    phi_free = prob.k_end                     # unloaded tip angle, rad
    phi0 = prob.k_end * prob.s
    # march the target angle from the free angle (the branch connected to the unloaded shape)
    for steps in (1, 8, 32):
        nodes, f, total = phi0, 0.0, 0
        for lam in np.linspace(0.0, 1.0, steps + 1)[1:]:
            nodes, f, it = newton(nodes, f, phi_free + lam * (phi_t - phi_free))
            if it < 0:
                break
            total += it
        if it > 0 and prob.stable(nodes, f):
            return _finish(prob, nodes, f, L, EI, rt, total)
    raise ValueError(f"phi: tip angle {math.degrees(phi_t):.4g} deg is not reached by a stable "
                     f"equilibrium with a force along {math.degrees(theta):.4g} deg "
                     f"(free angle {math.degrees(phi_free):.4g} deg): out of range or buckling branch")


def force_from_angle(phi: float, length: float, ei: float, direction: float, mz: float = 0.0,
                     kappa0: float = 0.0, rigid_tip: float = 0.0) -> float:
    """Signed force magnitude (N) along ``direction`` that turns the tip to ``phi`` (eq 4.4)."""
    return solve_force(phi, length, ei, direction, mz, kappa0, rigid_tip).force
