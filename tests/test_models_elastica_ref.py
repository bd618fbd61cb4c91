"""Independent exact-elastica references for the model tests, and their own checks.

Two references that share no code with ``shared.models``:

* ``bvp_tip`` — the cantilever as a first-order boundary-value problem in (x, y, φ, M),
  solved by ``scipy.integrate.solve_bvp`` with load stepping (a different formulation and
  solver from the library's Chebyshev collocation);
* ``quadrature_vertical`` — the closed-form integrals of eqs 2.16-2.18 for a vertical tip
  force on a straight beam, by adaptive quadrature with the endpoint singularity weighted.

Both are checked here against Bisshopp & Drucker's classical values.
"""
import math
import warnings

import numpy as np
import pytest
from scipy import integrate, optimize

# Bisshopp & Drucker (1945): vertical tip load on a straight cantilever, PL²/EI -> (δv/L, δh/L)
BISSHOPP_DRUCKER = {1.0: (0.3017, 0.0564), 10.0: (0.8106, 0.5550)}


def bvp_tip(length, ei, fx=0.0, fy=0.0, mz=0.0, kappa0=0.0, rigid_tip=0.0, steps=4, tol=1e-8):
    """Tip [x, y, φ] at the distal end of the rigid tip, by solve_bvp on y = (x, y, φ, M)
    in units of L and EI/L (s̄ = s/L, M̄ = M·L/EI, f̄ = F·L²/EI)."""
    L = float(length)
    gx, gy = fx * L * L / ei, fy * L * L / ei
    m_bar, k_bar, lam_r = mz * L / ei, kappa0 * L, rigid_tip / L

    def rhs(s, y, load):
        _, _, phi, m = y
        return np.vstack([np.cos(phi), np.sin(phi), k_bar + m, load * (gx * np.sin(phi) - gy * np.cos(phi))])

    s = np.linspace(0.0, 1.0, 101)
    k_free = k_bar + m_bar
    phi0 = k_free * s
    if abs(k_free) > 1e-12:
        x0, y0 = np.sin(phi0) / k_free, (1 - np.cos(phi0)) / k_free
    else:
        x0, y0 = s, 0 * s
    guess = np.vstack([x0, y0, phi0, m_bar + 0 * s])
    sol = None
    for load in np.linspace(0.0, 1.0, steps + 1)[1:]:
        def bc(ya, yb, load=load):
            phiL = yb[2]
            m_tip = m_bar + load * lam_r * (gy * math.cos(phiL) - gx * math.sin(phiL))
            return np.array([ya[0], ya[1], ya[2], yb[3] - m_tip])
        sol = integrate.solve_bvp(lambda s_, y_, load=load: rhs(s_, y_, load), bc, s, guess,
                                  tol=tol, max_nodes=100000)
        assert sol.success, sol.message
        s, guess = sol.x, sol.y
    xL, yL, phiL, _ = sol.y[:, -1]
    return np.array([L * xL + rigid_tip * math.cos(phiL), L * yL + rigid_tip * math.sin(phiL), phiL])


def quadrature_vertical(alpha2):
    """(δv/L, δh/L, Φ) of a straight cantilever under a vertical end force, PL²/EI = alpha2:
    eq 2.16 solved for Φ, then eqs 2.17/2.18, with n = 0, Mz = 0, 1/Ri = 0."""
    alpha = math.sqrt(alpha2)

    def integral(weight, Phi):
        # ∫_0^Φ w(φ) / sqrt(sin Φ − sin φ) dφ, endpoint singularity (Φ−φ)^-1/2 taken by 'alg'
        def smooth(p):
            d = Phi - p
            # sin Φ − sin φ = 2 cos((Φ+φ)/2) sin((Φ−φ)/2), written so it stays exact as φ → Φ
            half = 0.5 * d
            sinc = math.sin(half) / half if half > 0 else 1.0
            ratio = 1.0 / (math.cos(0.5 * (Phi + p)) * sinc)
            return weight(p) * math.sqrt(ratio)
        with warnings.catch_warnings():
            # quad may report round-off near its tolerance; the values are checked against
            # Bisshopp-Drucker below, so a pessimistic warning is not a failure
            warnings.simplefilter("ignore", integrate.IntegrationWarning)
            val, _ = integrate.quad(smooth, 0.0, Phi, weight="alg", wvar=(0.0, -0.5),
                                    epsabs=1e-12, epsrel=1e-10, limit=200)
        return val

    Phi = optimize.brentq(lambda P: integral(lambda p: 1.0, P) / math.sqrt(2) - alpha,
                          1e-9, math.pi / 2 - 1e-12, xtol=1e-15)
    a = integral(math.cos, Phi) / (alpha * math.sqrt(2))         # eq 2.17: a = (L − δx)/L
    dv = integral(math.sin, Phi) / (alpha * math.sqrt(2))        # eq 2.18
    return dv, 1.0 - a, Phi


@pytest.mark.parametrize("alpha2", sorted(BISSHOPP_DRUCKER))
def test_references_agree_with_bisshopp_drucker(alpha2):
    dv, dh, _ = quadrature_vertical(alpha2)
    assert (dv, dh) == pytest.approx(BISSHOPP_DRUCKER[alpha2], abs=6e-5)
    tip = bvp_tip(1.0, 1.0, fy=-alpha2)
    assert tip[1] == pytest.approx(-dv, abs=1e-9)
    assert 1.0 - tip[0] == pytest.approx(dh, abs=1e-9)


def test_bvp_reference_pure_moment_is_a_circle():
    tip = bvp_tip(0.065, 5.9e-4, mz=5.9e-4 / 0.065 * 1.5)
    R = 0.065 / 1.5
    assert tip == pytest.approx([R * math.sin(1.5), R * (1 - math.cos(1.5)), 1.5], abs=1e-11)
