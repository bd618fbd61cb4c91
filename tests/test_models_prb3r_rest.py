"""PRB 3R about rest angles: the actuated free configuration Θ⁰ with the springs acting about
it, k_i·(Θ_i − Θ⁰_i) = τ_i (shared/models/prb3r.py). Checked against an independent solve of
the three joint equilibria with scipy, and against the tip-moment form it generalises."""
import math

import numpy as np
import pytest
from scipy.optimize import root

from shared.models.prb3r import PRB3R

L, EI, TIP = 0.065, 2.0e-3, 0.015
MODEL = PRB3R(L, EI, (0.08, 0.32, 0.42, 0.18), (3.2, 2.7, 2.2), rigid_tip=TIP)
# free configurations whose bend sits at different places (not proportional to 1/k_i)
RESTS = np.array([[0.05, 0.30, 0.60], [0.45, 0.35, 0.10], [0.20, 0.20, 0.20], [0.0, 0.9, 0.4]])
LOADS = np.array([[-0.10, 0.05], [0.0, -0.2], [-0.25, -0.1], [0.05, 0.15]])      # N


def reference_statics(model: PRB3R, rest, fx, fy):
    """Θ solving k_i (Θ_i − Θ⁰_i) = (Jᵀ F)_i by scipy's root finder, from the rest shape
    with the load stepped up (the branch a tip follows as it is loaded)."""
    k = model.stiffness
    th = np.array(rest, dtype=float)
    for lam in np.linspace(0.1, 1.0, 10):
        def eq(t):
            return k * (t - rest) - model.jacobian(t).T @ np.array([lam * fx, lam * fy, 0.0])
        sol = root(eq, th, tol=1e-13)
        th = sol.x
    assert np.abs(eq(th)).max() < 1e-12 * k.max()
    return th


@pytest.mark.parametrize("i", range(len(RESTS)))
def test_statics_about_rest_angles_matches_an_independent_solve(i):
    for fx, fy in LOADS:
        want = reference_statics(MODEL, RESTS[i], fx, fy)
        got = MODEL.statics(fx, fy, rest=RESTS[i])
        assert np.allclose(got, want, atol=1e-9)
        assert np.allclose(MODEL.forward(fx, fy, rest=RESTS[i]), MODEL.pose(want), atol=1e-12)


def test_unloaded_tip_sits_at_the_rest_configuration():
    assert np.allclose(MODEL.forward(np.zeros(4), 0.0, rest=RESTS), MODEL.pose(RESTS), atol=1e-12)


def test_batched_rest_angles_broadcast_with_the_loads():
    got = MODEL.forward(LOADS[:, 0], LOADS[:, 1], rest=RESTS)
    one_by_one = np.array([MODEL.forward(fx, fy, rest=r) for (fx, fy), r in zip(LOADS, RESTS)])
    want = np.array([MODEL.pose(reference_statics(MODEL, r, fx, fy)) for (fx, fy), r in zip(LOADS, RESTS)])
    assert np.allclose(got, want, atol=1e-9) and np.allclose(one_by_one, want, atol=1e-9)


def test_tip_moment_is_the_rest_angles_of_its_moment_distribution():
    phi_free = np.radians([20.0, 55.0, 95.0])
    rest = MODEL.moment_rest_angles(phi_free)
    assert np.allclose(rest.sum(axis=-1), phi_free)
    mz = MODEL.actuation_moment(phi_free)
    for fx, fy in LOADS:
        assert np.allclose(MODEL.forward(fx, fy, rest=rest), MODEL.forward(fx, fy, mz), atol=1e-12)


def test_force_from_angle_about_rest_angles_recovers_the_force():
    for rest in RESTS:
        for f, direction in ((0.1, -math.pi / 2), (0.2, math.radians(200.0)), (0.05, math.radians(-30.0))):
            th = reference_statics(MODEL, rest, f * math.cos(direction), f * math.sin(direction))
            phi = float(th.sum())
            assert MODEL.force_from_angle(phi, 0.0, direction, rest=rest) == pytest.approx(f, rel=1e-7)
    # batched: one call for every rest set
    phis = np.array([reference_statics(MODEL, r, 0.0, -0.1).sum() for r in RESTS])
    got = MODEL.force_from_angle(phis, 0.0, -math.pi / 2, rest=RESTS)
    assert np.allclose(got, 0.1, rtol=1e-7)


def test_full_pose_estimate_about_rest_angles():
    rest = RESTS[0]
    th = reference_statics(MODEL, rest, -0.08, -0.12)
    est = MODEL.estimate_force(MODEL.pose(th), 0.0, rest=rest)
    assert est.ok and est.fx == pytest.approx(-0.08, abs=1e-6) and est.fy == pytest.approx(-0.12, abs=1e-6)


@pytest.mark.parametrize("bad", [[0.1, 0.2], [[0.1, 0.2, 0.3, 0.4]], [0.1, math.nan, 0.2], "abc"])
def test_bad_rest_angles_are_refused_by_name(bad):
    with pytest.raises(ValueError, match="rest"):
        MODEL.forward(0.0, -0.1, rest=bad)
    with pytest.raises(ValueError, match="rest"):
        MODEL.force_from_angle(0.5, 0.0, -math.pi / 2, rest=bad)
