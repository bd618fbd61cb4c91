"""Soft tissue: indentation with a nonlinear force-depth law and depth-scaled damping.

Beside :class:`sim.contact.WallContact`'s linear penalty wall, a Hunt-Crossley contact
(Hunt & Crossley 1975; the usual law for indenting soft tissue): for an indentation p > 0 of
the tip point into the (moving) surface, the normal force on the catheter is

    F_n = K pⁿ + Λ pⁿ ṗ,        ṗ = (p − p_prev)/Δt   (implicit Euler on the rate),

stiffening with depth (exponent n, 1.5 for a Hertzian indenter) and, unlike Kelvin-Voigt,
with no force jump at touch-down, since the damping vanishes with the depth. K and Λ are set
from the tangent values at a reference depth p_r (``tissue.soft_depth_mm``):
dF_n/dp|_{p_r, ṗ=0} = n K p_rⁿ⁻¹ = ``tissue.stiffness`` (≈ 0.1 N/mm for myocardium) and
Λ p_rⁿ = ``tissue.damping``. The tangential stick/slip law (penalty anchor, Coulomb cone) and
the trial ``load()`` / ``commit()`` split are the wall's; the Newton Jacobian uses

    ∂F_n/∂p = n K pⁿ⁻¹ + Λ (n pⁿ⁻¹ ṗ + pⁿ/Δt),     ∂p/∂P = −n.
"""
from __future__ import annotations

from sim.config import TissueConfig
from sim.contact import WallContact


class SoftTissueContact(WallContact):
    """Hunt-Crossley soft tissue (see the module docstring); otherwise a :class:`WallContact`."""

    def __init__(self, tissue: TissueConfig) -> None:
        super().__init__(tissue)
        n = tissue.soft_exponent
        p_ref = tissue.soft_depth_mm * 1e-3
        self.exponent = n
        self.k_soft = tissue.stiffness / (n * p_ref ** (n - 1.0))
        """K, N/mⁿ."""
        self.lam = tissue.damping / p_ref ** n
        """Λ, N·s/mⁿ⁺¹."""

    def _normal(self, pen: float) -> tuple[float, float]:
        n = self.exponent
        rate = (pen - max(self._p_prev, 0.0)) / self.dt
        pn = pen ** n
        dpn = n * pen ** (n - 1.0)
        fn = self.k_soft * pn + self.lam * pn * rate
        return fn, self.k_soft * dpn + self.lam * (dpn * rate + pn / self.dt)


def make_contact(tissue: TissueConfig) -> WallContact:
    """The tissue contact model ``tissue.model`` names (``wall`` or ``soft``)."""
    return SoftTissueContact(tissue) if tissue.model == "soft" else WallContact(tissue)


__all__ = ["SoftTissueContact", "make_contact"]
