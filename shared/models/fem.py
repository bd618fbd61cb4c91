"""Finite-element cantilever (thesis §2.3.4): 2D frame elements, loads in increments.

Each element carries the 6×6 Euler-Bernoulli frame stiffness of eq 2.22 in its own frame;
the catheter's deflections are large, so the element frame rotates with the element
(co-rotational formulation) and the global tangent stiffness is rebuilt at every
equilibrium iteration. The tip loads are applied in ``load_steps`` equal increments, each
brought to equilibrium by Newton-Raphson (eq 2.23, K·ΔU = F − F_int), with the base node
clamped (eq 2.24). The tip moment (the pull wire's bending, eq 2.20) acts first, as on the
catheter, and only the force is ramped. An initial curvature κ0 gives an initially curved (stress-free) mesh; a
rigid tip is a final element far stiffer than the rest.

Units: m, N, N·m, rad; frame of docs/architecture.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.models._check import finite_scalar, non_negative, positive

_RIGID_FACTOR = 1e4        # EI of the rigid-tip element relative to the flexing section


@dataclass(frozen=True)
class FemSolution:
    nodes: np.ndarray
    """(n+1, 2) deformed node positions, m (the rigid tip's end node last, if any)."""
    rotations: np.ndarray
    """Nodal slope angles, rad (initial tangent + rotation)."""
    tip: np.ndarray
    """[x, y, φ] of the last node (m, m, rad)."""
    iterations: int
    """Newton iterations over all load steps."""


def _element_state(X, u, L0, c0, s0, EI, EA):
    """Internal forces (ne, 6) and tangent stiffness (ne, 6, 6) of all elements."""
    d = X[1:] - X[:-1] + u[1:, :2] - u[:-1, :2]
    Ln = np.hypot(d[:, 0], d[:, 1])
    c, s = d[:, 0] / Ln, d[:, 1] / Ln
    th1, th2 = u[:-1, 2], u[1:, 2]
    # rigid rotation of the chord, unwrapped next to the nodal rotations
    alpha = np.arctan2(c0 * s - s0 * c, c0 * c + s0 * s)
    mean = 0.5 * (th1 + th2)
    alpha = alpha + 2.0 * np.pi * np.round((mean - alpha) / (2.0 * np.pi))
    tb1, tb2 = th1 - alpha, th2 - alpha
    N = EA * (Ln - L0) / L0
    M1 = EI / L0 * (4.0 * tb1 + 2.0 * tb2)          # local eq 2.22, bending block
    M2 = EI / L0 * (2.0 * tb1 + 4.0 * tb2)
    ne = len(L0)
    zero = np.zeros(ne)
    r = np.stack([-c, -s, zero, c, s, zero], axis=1)
    z = np.stack([s, -c, zero, -s, c, zero], axis=1)
    e3 = np.zeros((ne, 6))
    e3[:, 2] = 1.0
    e6 = np.zeros((ne, 6))
    e6[:, 5] = 1.0
    b1 = e3 - z / Ln[:, None]
    b2 = e6 - z / Ln[:, None]
    f = r * N[:, None] + b1 * M1[:, None] + b2 * M2[:, None]
    B = np.stack([r, b1, b2], axis=1)                                     # (ne, 3, 6)
    Kl = np.zeros((ne, 3, 3))
    Kl[:, 0, 0] = EA / L0
    Kl[:, 1, 1] = Kl[:, 2, 2] = 4.0 * EI / L0
    Kl[:, 1, 2] = Kl[:, 2, 1] = 2.0 * EI / L0
    K = np.einsum("eai,eab,ebj->eij", B, Kl, B)
    K += np.einsum("ei,ej->eij", z, z) * (N / Ln)[:, None, None]
    rz = np.einsum("ei,ej->eij", r, z)
    K += (rz + np.swapaxes(rz, 1, 2)) * ((M1 + M2) / Ln ** 2)[:, None, None]
    return f, K


def internal_forces(X, u, L0, c0, s0, EI, EA):
    """Assembled internal force vector (3(n+1),) — exposed for tangent checks."""
    f, _ = _element_state(X, u, L0, c0, s0, EI, EA)
    return _assemble_vector(f, len(X))


def _assemble_vector(fe, n_nodes):
    F = np.zeros(3 * n_nodes)
    idx = 3 * np.arange(n_nodes - 1)[:, None] + np.arange(6)[None, :]
    np.add.at(F, idx, fe)
    return F


def _assemble_matrix(Ke, n_nodes):
    K = np.zeros((3 * n_nodes, 3 * n_nodes))
    idx = 3 * np.arange(n_nodes - 1)[:, None] + np.arange(6)[None, :]
    np.add.at(K, (idx[:, :, None], idx[:, None, :]), Ke)
    return K


def mesh(length: float, n_elements: int, kappa0: float = 0.0, rigid_tip: float = 0.0):
    """Initial nodes (on the arc of curvature κ0), initial tangent angles, element data."""
    s = np.linspace(0.0, length, n_elements + 1)
    phi0 = kappa0 * s
    if abs(kappa0) > 1e-12:
        X = np.column_stack([np.sin(phi0) / kappa0, (1.0 - np.cos(phi0)) / kappa0])
    else:
        X = np.column_stack([s, np.zeros_like(s)])
    if rigid_tip > 0.0:
        end = X[-1] + rigid_tip * np.array([math.cos(phi0[-1]), math.sin(phi0[-1])])
        X = np.vstack([X, end])
        phi0 = np.append(phi0, phi0[-1])
    return X, phi0


def solve(length: float, ei: float, fx: float = 0.0, fy: float = 0.0, mz: float = 0.0,
          kappa0: float = 0.0, rigid_tip: float = 0.0, n_elements: int = 20, load_steps: int = 20,
          ea: float | None = None, tol: float = 1e-9, max_iter: int = 30) -> FemSolution:
    """Large-deflection FEM solution under dead tip loads at the last node.

    ``ea`` (N) is the axial rigidity; by default 1e5·EI/L², making the section practically
    inextensible, as the beam model assumes. Raises ValueError naming ``load_steps`` when an
    increment fails to converge (too coarse a step or a buckling load)."""
    L = positive("length", length)
    EI = positive("ei", ei)
    fx, fy, mz = (finite_scalar(n, v) for n, v in (("fx", fx), ("fy", fy), ("mz", mz)))
    kappa0 = finite_scalar("kappa0", kappa0)
    rt = non_negative("rigid_tip", rigid_tip)
    for name, v in (("n_elements", n_elements), ("load_steps", load_steps), ("max_iter", max_iter)):
        if not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an int >= 1, got {v!r}")
    EA = 1e5 * EI / L ** 2 if ea is None else positive("ea", ea)
    positive("tol", tol)

    X, phi0 = mesh(L, n_elements, kappa0, rt)
    n_nodes = len(X)
    d0 = X[1:] - X[:-1]
    L0 = np.hypot(d0[:, 0], d0[:, 1])
    c0, s0 = d0[:, 0] / L0, d0[:, 1] / L0
    EIe = np.full(len(L0), EI)
    if rt > 0.0:
        EIe[-1] = _RIGID_FACTOR * EI
    EAe = np.full(len(L0), EA)
    if rt > 0.0:
        EAe[-1] = _RIGID_FACTOR * EA

    free = np.arange(3, 3 * n_nodes)              # eq 2.24: node 0 clamped
    F_moment = np.zeros(3 * n_nodes)
    F_moment[-1] = mz
    F_force = np.zeros(3 * n_nodes)
    F_force[-3:-1] = (fx, fy)
    f_ref = max(math.hypot(fx, fy), abs(mz) / L, EI / L ** 2) * L
    # the pull wire bends the tip before anything touches it: start from the moment-only
    # shape (the arc of curvature κ0 + mz/EI, exact for the continuum), bring it to the
    # mesh's equilibrium, then apply the force in increments
    X_bent, phi_bent = mesh(L, n_elements, kappa0 + mz / EI, rt)
    u = np.column_stack([X_bent - X, phi_bent - phi0])
    total = 0

    def equilibrate(F_ext, label):
        nonlocal total
        for _ in range(max_iter):
            fe, Ke = _element_state(X, u, L0, c0, s0, EIe, EAe)
            R = (F_ext - _assemble_vector(fe, n_nodes))[free]
            K = _assemble_matrix(Ke, n_nodes)[np.ix_(free, free)]
            du = np.linalg.solve(K, R)
            u.ravel()[free] += du
            total += 1
            # equilibrium, or a correction at round-off level (stiff axial terms limit |R|)
            if np.linalg.norm(R) <= tol * f_ref or np.max(np.abs(du)) <= 1e-14 * (1.0 + L):
                return
        raise ValueError(f"load_steps: {label} did not converge in {max_iter} iterations "
                         "(use more steps, or the load buckles the beam)")

    equilibrate(F_moment, "the moment-only shape")
    for step in range(1, load_steps + 1):
        equilibrate(F_moment + F_force * (step / load_steps), f"increment {step}/{load_steps}")
    nodes = X + u[:, :2]
    rot = phi0 + u[:, 2]
    return FemSolution(nodes=nodes, rotations=rot, tip=np.array([nodes[-1, 0], nodes[-1, 1], rot[-1]]),
                       iterations=total)


def tip_pose(length: float, ei: float, fx: float = 0.0, fy: float = 0.0, mz: float = 0.0,
             kappa0: float = 0.0, rigid_tip: float = 0.0, n_elements: int = 20,
             load_steps: int = 20) -> np.ndarray:
    """[x, y, φ] of the loaded tip (m, m, rad) by the incremental co-rotational FEM."""
    return solve(length, ei, fx, fy, mz, kappa0, rigid_tip, n_elements, load_steps).tip
