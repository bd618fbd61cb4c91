"""The simulator's discrete rod against an independent exact elastica, statics and finite differences."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from sim.config import BenchConfig, TissueConfig
from sim.contact import WallContact
from sim.rod import Rod, dead_load

L, EI = 0.065, 1.0e-3


def elastica_tip(fx: float, fy: float, mz: float, rigid: float = 0.0) -> np.ndarray:
    """Exact planar elastica (clamped at s = 0, uniform EI) by shooting on the base moment.

    EI θ' = m, m' = −(t × F)_z, end condition m(L) = mz + (rigid · t(θ_L)) × F for a rigid link
    of length ``rigid`` carrying the load at its end. Returns [x, y, phi] of the load point.
    """
    def rhs(s, y):
        th, m = y[2], y[3]
        return [np.cos(th), np.sin(th), m / EI, -(np.cos(th) * fy - np.sin(th) * fx)]

    def end(m0):
        y = solve_ivp(rhs, (0.0, L), [0.0, 0.0, 0.0, m0], rtol=1e-11, atol=1e-14).y[:, -1]
        th = y[2]
        return y[3] - (mz + rigid * (np.cos(th) * fy - np.sin(th) * fx)), y

    grid = np.linspace(-0.1, 0.1, 201)
    vals = [end(m)[0] for m in grid]
    for a, b, va, vb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
        if np.sign(va) != np.sign(vb):
            m0 = brentq(lambda m: end(m)[0], a, b, xtol=1e-16)
            y = end(m0)[1]
            return np.array([y[0] + rigid * np.cos(y[2]), y[1] + rigid * np.sin(y[2]), y[2]])
    raise AssertionError("no root bracketed")


LOADS = [
    (0.0, 0.0, 0.03),        # pure moment: bends to ~112 deg
    (0.0, 0.0, -0.015),
    (0.0, 0.3, 0.0),         # transverse tip force
    (-0.25, 0.15, 0.0),      # oblique force with axial compression
    (0.1, -0.4, 0.02),       # force and moment
]


@pytest.mark.parametrize("fx,fy,mz", LOADS)
def test_rod_tip_within_0p2_percent_of_length_of_exact_elastica_at_40_segments(fx, fy, mz):
    rod = Rod(L, EI, 40)
    sol = rod.solve(np.zeros(41), dead_load(fx, fy), mz)
    ref = elastica_tip(fx, fy, mz)
    assert sol.converged
    assert np.hypot(*(sol.tip[:2] - ref[:2])) < 0.002 * L
    assert abs(sol.tip[2] - ref[2]) < 0.005


def test_pure_moment_gives_the_circular_arc():
    mz = 0.03
    sol = Rod(L, EI, 40).solve(np.zeros(41), None, mz)
    k = mz / EI
    exact = np.array([np.sin(k * L) / k, (1 - np.cos(k * L)) / k, k * L])
    assert np.hypot(*(sol.tip[:2] - exact[:2])) < 0.002 * L
    assert sol.tip[2] == pytest.approx(k * L, abs=1e-9)   # the discrete rod gets the end angle exactly


def test_error_falls_quadratically_with_segments():
    ref = elastica_tip(-0.25, 0.15, 0.0)
    errs = []
    for n in (10, 20, 40):
        sol = Rod(L, EI, n).solve(np.zeros(n + 1), dead_load(-0.25, 0.15))
        errs.append(np.hypot(*(sol.tip[:2] - ref[:2])))
    assert errs[1] < errs[0] / 3.0 and errs[2] < errs[1] / 3.0


def test_rigid_tip_link_carries_the_load_at_its_end():
    rod = Rod(L, EI, 40, tip_length=0.015)
    sol = rod.solve(np.zeros(41), dead_load(0.05, 0.2))
    ref = elastica_tip(0.05, 0.2, 0.0, rigid=0.015)
    assert np.hypot(*(sol.tip[:2] - ref[:2])) < 0.002 * (L + 0.015)


def test_intrinsic_curvature_equals_the_equivalent_end_moment_for_uniform_curvature():
    # a uniform intrinsic curvature k0 gives the same shape as the end moment EI*k0 (unloaded)
    rod = Rod(L, EI, 40)
    k0 = 25.0
    free = rod.free_angles(k0 * rod.cell)
    assert rod.tip_pose(free)[2] == pytest.approx(k0 * L)
    bent = rod.solve(np.zeros(41), None, EI * k0)
    assert np.allclose(rod.tip_pose(free), bent.tip, atol=1e-12)


def test_compliant_base_rotates_and_slips_as_the_statics_require():
    k_rot, k_slip = 0.05, 300.0
    rod = Rod(L, EI, 40, tip_length=0.015, base_rot_stiffness=k_rot, base_slip_stiffness=k_slip)
    f = np.array([0.08, -0.25])
    sol = rod.solve(np.full(41, 0.02), dead_load(*f), slip0=-0.002)
    p = sol.tip[:2] - np.array([sol.q[0], 0.0])   # moment about the (slipped) base point
    moment = p[0] * f[1] - p[1] * f[0]
    assert sol.q[1] == pytest.approx(moment / k_rot, rel=1e-8)
    assert sol.q[0] == pytest.approx(-0.002 + f[0] / k_slip, rel=1e-8)


def test_unloaded_solve_is_the_closed_form_rest_shape():
    rod = Rod(L, EI, 40, tip_length=0.015, base_rot_stiffness=0.05, base_slip_stiffness=300.0)
    alpha = np.linspace(0.0, 0.06, 41)
    sol = rod.solve(alpha, dead_load(0.0, 0.0), q0=np.zeros(rod.size) + 0.1, slip0=-0.001)
    assert np.allclose(sol.q, rod.free_angles(alpha, -0.001), atol=1e-10)


def test_newton_hessian_matches_finite_differences_of_the_residual_with_contact():
    cfg = BenchConfig()
    rod = Rod(L, EI, 20, tip_length=0.015, base_rot_stiffness=0.05, base_slip_stiffness=300.0)
    alpha = np.full(21, 0.06)
    q = rod.free_angles(alpha)
    tip = rod.tip_pose(q)
    # a wall 3 mm inside the free tip, normal against the tip direction, stuck and sliding cases
    for friction in (5.0, 0.05):
        tissue = TissueConfig(point=tuple(tip[:2] - 0.003 * np.array([np.cos(tip[2]), np.sin(tip[2])])),
                              normal=(-np.cos(tip[2] + 0.3), -np.sin(tip[2] + 0.3)), friction=friction)
        wall = WallContact(tissue)
        wall.begin(0.0, 0.002)
        b = np.zeros(rod.size)
        b[1:] = rod._D.T @ (rod.k_joint * alpha)
        r0, hess, _ = rod._residual(q, b, wall.load, 0.0, rod._ell, True)
        fd = np.empty((rod.size, rod.size))
        eps = 1e-7
        for j in range(rod.size):
            dq = np.zeros(rod.size)
            dq[j] = eps
            rp = rod._residual(q + dq, b, wall.load, 0.0, rod._ell, False)[0]
            rm = rod._residual(q - dq, b, wall.load, 0.0, rod._ell, False)[0]
            fd[:, j] = (rp - rm) / (2 * eps)
        assert np.allclose(hess, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))
    assert cfg.catheter.segments >= 40


def test_warm_start_converges_in_few_iterations():
    rod = Rod(L, EI, 40, tip_length=0.015, base_rot_stiffness=0.05, base_slip_stiffness=300.0)
    alpha = np.full(41, 0.04)
    cold = rod.solve(alpha, dead_load(0.05, -0.2))
    warm = rod.solve(alpha * 1.002, dead_load(0.05, -0.2), q0=cold.q)
    assert cold.converged and warm.converged
    assert warm.iterations <= 3 < cold.iterations + 1
