"""Co-rotational FEM (§2.3.4) against the exact elastica reference."""
import math

import numpy as np
import pytest

from shared.models import fem
from test_models_elastica_ref import bvp_tip, quadrature_vertical


@pytest.mark.parametrize("alpha2", [1.0, 5.0, 10.0])
def test_vertical_force_within_half_percent_of_L_at_20_load_steps(alpha2):
    dv, dh, _ = quadrature_vertical(alpha2)
    tip = fem.tip_pose(1.0, 1.0, fy=-alpha2, load_steps=20)
    assert math.hypot(tip[0] - (1.0 - dh), tip[1] + dv) <= 0.005


@pytest.mark.parametrize("f, theta, m, k0, lam", [
    (10.0, 0.3, 0.0, 0.0, 0.0), (6.0, -math.pi / 2, 1.5, 0.0, 0.0), (6.0, -math.pi / 2, 0.0, 1.5, 0.0),
    (10.0, -2.5, 2.0, 0.0, 0.0),                    # curls past 180 deg: moment first, then the force
    (4.0, math.pi, 1.0, 0.0, 0.23), (6.0, -2.0, 1.0, 0.0, 0.23), (0.0, 0.0, 2.0, 0.0, 0.0),
])
def test_general_loads_within_half_percent_of_L(f, theta, m, k0, lam):
    L, EI = 0.065, 5.9e-4
    F = f * EI / L ** 2
    args = dict(fx=F * math.cos(theta), fy=F * math.sin(theta), mz=m * EI / L, kappa0=k0 / L, rigid_tip=lam * L)
    ref = bvp_tip(L, EI, **args)
    tip = fem.tip_pose(L, EI, **args)
    assert math.hypot(*(tip[:2] - ref[:2])) <= 0.005 * L
    assert tip[2] == pytest.approx(ref[2], abs=0.01)


def test_tangent_stiffness_is_the_derivative_of_internal_forces():
    X, _ = fem.mesh(1.0, 5, kappa0=0.7)
    d0 = X[1:] - X[:-1]
    L0 = np.hypot(*d0.T)
    c0, s0 = d0[:, 0] / L0, d0[:, 1] / L0
    EI, EA = np.ones(5), 100.0 * np.ones(5)
    u = np.random.default_rng(0).normal(0.0, 0.05, (6, 3))
    fe, Ke = fem._element_state(X, u, L0, c0, s0, EI, EA)
    K = fem._assemble_matrix(Ke, 6)
    h = 1e-7
    fd = np.zeros_like(K)
    for j in range(18):
        up, um = u.copy(), u.copy()
        up.ravel()[j] += h
        um.ravel()[j] -= h
        fd[:, j] = (fem.internal_forces(X, up, L0, c0, s0, EI, EA) - fem.internal_forces(X, um, L0, c0, s0, EI, EA)) / (2 * h)
    assert np.max(np.abs(K - fd)) <= 1e-8 * np.max(np.abs(K))


def test_unloaded_curved_mesh_is_stress_free_and_bad_input_named():
    sol = fem.solve(0.065, 5.9e-4, kappa0=20.0)
    assert sol.iterations == 21 and sol.tip[2] == pytest.approx(20.0 * 0.065)   # one Newton step each
    with pytest.raises(ValueError, match="load_steps"):
        fem.solve(1.0, 1.0, fy=-1.0, load_steps=0)
    with pytest.raises(ValueError, match="ei"):
        fem.solve(1.0, -1.0)
    with pytest.raises(ValueError, match="fx"):
        fem.solve(1.0, 1.0, fx=float("nan"))
