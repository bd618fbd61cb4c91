"""Point contact between the distal end of the rigid tip and a flat moving tissue wall.

The wall surface passes through ``c(t) = c₀ + z(t)·n`` (n: unit outward normal, z: the tissue
motion offset, m) and is Kelvin-Voigt artificial tissue: for a penetration p = (c − P)·n > 0
of the tip point P, the normal force on the catheter is

    F_n = k p + c_d (p − p_prev)/Δt      (≥ 0; implicit Euler on the damping)

Tangentially the tip sticks to a material point of the wall (anchor a along t = (−n_y, n_x))
through a penalty spring, F_t = −k_t (s − a) with s = (P − c₀)·t, and slides when that exceeds
the Coulomb cone, F_t = σ μ F_n (σ the sign of the stuck trial force). :meth:`WallContact.load`
gives the force and its analytic Jacobian ∂F/∂P for the rod's Newton solve; :meth:`commit`
records the converged state (penetration, anchor) at the end of each solve; :meth:`save` and
:meth:`restore` take it back when a solve tried in substeps is abandoned. The normal law is
one method (``_normal``), so another tissue (:mod:`sim.soft_tissue`) changes only that.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.config import TissueConfig


@dataclass(frozen=True)
class ContactState:
    """Result of a committed contact evaluation."""

    force: np.ndarray
    """Force on the catheter (2,), N, base frame."""
    normal_force: float
    """F_n ≥ 0, N."""
    penetration: float
    """p (m); negative = gap."""
    sliding: bool
    in_contact: bool


class WallContact:
    """Penalty contact with Coulomb friction against the tissue wall (see the module docstring)."""

    def __init__(self, tissue: TissueConfig) -> None:
        self.cfg = tissue
        self.n = np.array(tissue.normal, dtype=float)
        self.t = np.array([-self.n[1], self.n[0]])
        self.c0 = np.array(tissue.point, dtype=float)
        self.offset = 0.0
        self.dt = 1e-3
        self._p_prev = 0.0
        self._anchor: float | None = None
        self._s_prev = 0.0
        self._nx, self._ny = float(self.n[0]), float(self.n[1])
        self._c0x, self._c0y = float(self.c0[0]), float(self.c0[1])
        self._cx, self._cy = self._c0x, self._c0y
        self._zero2 = np.zeros(2)
        self._zero22 = np.zeros((2, 2))
        self._nn = np.outer(self.n, self.n)
        self._tt = np.outer(self.t, self.t)
        self._tn = np.outer(self.t, self.n)

    def begin(self, offset: float, dt: float) -> None:
        """Set the wall's motion offset z (m) for the coming solve spanning ``dt`` (s)."""
        self.offset = float(offset)
        self.dt = float(dt)
        self._cx = float(self.c0[0] + self.offset * self.n[0])
        self._cy = float(self.c0[1] + self.offset * self.n[1])

    def surface_point(self) -> np.ndarray:
        """A point of the (moved) wall surface, m."""
        return self.c0 + self.offset * self.n

    def gap(self, p: np.ndarray) -> float:
        """Signed distance of the point p from the wall surface (m), positive outside."""
        return float((np.asarray(p) - self.surface_point()) @ self.n)

    def _evaluate(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float, bool]:
        nx, ny = self._nx, self._ny
        px, py = float(p[0]), float(p[1])
        pen = (self._cx - px) * nx + (self._cy - py) * ny
        if pen <= 0.0:
            return self._zero2, self._zero22, 0.0, pen, False
        cfg = self.cfg
        fn, k_eff = self._normal(pen)
        if fn <= 0.0:                                         # separating faster than the tissue recovers
            return self._zero2, self._zero22, 0.0, pen, False
        s = (px - self._c0x) * -ny + (py - self._c0y) * nx   # t = (−n_y, n_x)
        anchor = self._anchor if self._anchor is not None else self._s_prev
        ft = -cfg.tangential_stiffness * (s - anchor)
        limit = cfg.friction * fn
        if abs(ft) <= limit:
            force = np.array([fn * nx - ft * ny, fn * ny + ft * nx])
            dfdp = -k_eff * self._nn - cfg.tangential_stiffness * self._tt
            return force, dfdp, fn, pen, False
        sigma = 1.0 if ft > 0 else -1.0
        f_t = sigma * limit
        force = np.array([fn * nx - f_t * ny, fn * ny + f_t * nx])
        dfdp = -k_eff * self._nn - sigma * cfg.friction * k_eff * self._tn
        return force, dfdp, fn, pen, True

    def _normal(self, pen: float) -> tuple[float, float]:
        """Normal force F_n (N) at penetration ``pen`` > 0 (m) and its derivative dF_n/dp (N/m)."""
        cfg = self.cfg
        return (cfg.stiffness * pen + cfg.damping * (pen - max(self._p_prev, 0.0)) / self.dt,
                cfg.stiffness + cfg.damping / self.dt)

    def load(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Force on the catheter at tip point p (N) and ∂F/∂P (N/m); no state change."""
        force, dfdp, _, _, _ = self._evaluate(p)
        return force, dfdp

    def save(self) -> tuple:
        """The committed state (for :meth:`restore`: a rod solve tried in substeps and abandoned)."""
        return (self.offset, self.dt, self._p_prev, self._anchor, self._s_prev)

    def restore(self, saved: tuple) -> None:
        """Go back to a state from :meth:`save`."""
        offset, dt, self._p_prev, self._anchor, self._s_prev = saved
        self.begin(offset, dt)

    def commit(self, p: np.ndarray) -> ContactState:
        """Record the converged tip point p: penetration for the damping, stick anchor."""
        force, _, fn, pen, sliding = self._evaluate(p)
        force = force.copy()
        s = float((np.asarray(p) - self.c0) @ self.t)
        if fn > 0.0:
            if sliding:
                sigma = 1.0 if float(force @ self.t) > 0 else -1.0
                self._anchor = s + sigma * self.cfg.friction * fn / self.cfg.tangential_stiffness
            elif self._anchor is None:
                self._anchor = self._s_prev
        else:
            self._anchor = None
        self._p_prev = pen
        self._s_prev = s
        return ContactState(force=force, normal_force=fn, penetration=pen, sliding=sliding, in_contact=fn > 0.0)


__all__ = ["WallContact", "ContactState"]
