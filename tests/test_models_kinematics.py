"""Kinematic models (§5.3): constant-curvature arc and the D-H model of Table 5.1."""
import math

import numpy as np
import pytest

from shared.models import beam, kinematics as kin


def test_arc_pose_closed_form_and_straight_limit():
    assert kin.arc_pose(20.0, 0.065) == pytest.approx(
        [math.sin(1.3) / 20.0, (1 - math.cos(1.3)) / 20.0, 1.3], abs=1e-15)
    assert kin.arc_pose(0.0, 0.065) == pytest.approx([0.065, 0.0, 0.0])
    assert kin.arc_pose(1e-9, 0.065)[1] == pytest.approx(0.5e-9 * 0.065 ** 2, rel=1e-6)


def test_fit_arc_recovers_curvature_and_fits_noisy_points():
    pts = kin.arc_points(18.0, 0.065, 60)
    assert kin.fit_arc(pts) == pytest.approx(18.0, rel=1e-9)
    noisy = pts + np.random.default_rng(3).normal(0, 2e-4, pts.shape)
    assert kin.fit_arc(noisy) == pytest.approx(18.0, rel=0.03)


def test_dh_product_equals_eq_5_3():
    rng = np.random.default_rng(5)
    for _ in range(20):
        d1, d2, t1, d3, t2, d4, d5 = q = rng.uniform([0.019, 0, 0, 0.033, 1.6, 0, 0.0096],
                                                     [0.020, 0.004, 1.46, 0.040, 3.05, 0.002, 0.010])
        s12, c12 = math.sin(t1 + t2), math.cos(t1 + t2)
        eq_5_3 = np.array([[-1, 0, 0, 0],
                           [0, -s12, -c12, d2 + d3 * math.sin(t1) - d4 * s12 - d5 * c12],
                           [0, -c12, s12, d1 + d3 * math.cos(t1) - d4 * c12 + d5 * s12],
                           [0, 0, 0, 1]])
        assert np.allclose(kin.dh_transform(q), eq_5_3, atol=1e-14)
        assert kin.dh_pose(q)[2] == pytest.approx(t1 + t2 - math.pi / 2)      # eq 5.5


def test_jacobian_eq_5_4_by_finite_differences_and_never_singular():
    q = np.array([0.0195, 0.002, 0.7, 0.035, 2.3, 0.001, 0.0098])
    h = 1e-8
    fd = np.column_stack([(kin.dh_pose(q + h * e)[:2] - kin.dh_pose(q - h * e)[:2]) / (2 * h) for e in np.eye(7)])
    assert np.allclose(kin.dh_jacobian(q), fd, atol=1e-7)
    lim = kin.TABLE_5_1_LIMITS
    grid = np.stack(np.meshgrid(*[np.linspace(*lim[n], 3) for n in kin.JOINTS], indexing="ij"), -1).reshape(-1, 7)
    J = kin.dh_jacobian(grid)
    assert np.min(np.linalg.det(J @ np.swapaxes(J, -1, -2))) > 0.5


def test_dh_from_shape_reproduces_a_known_shape_exactly():
    # a beam bent by its pull-wire moment, then pushed: the model's end point and angle match
    L, EI = 0.065, 5.9e-4
    sol = beam.solve(L, EI, fy=-0.05, mz=beam.moment_for_angle(1.4, L, EI))
    s = np.linspace(0.0, L, 401)
    pts = sol.shape(401)
    q = kin.dh_from_shape(s, pts[:, 0], pts[:, 1], curvature=sol.curvature(s))
    assert kin.dh_pose(q.as_array())[:2] == pytest.approx(sol.tip[:2], abs=1e-9)
    assert kin.dh_pose(q.as_array())[2] == pytest.approx(sol.tip[2], abs=1e-6)   # trapezoid-integrated curvature
    # on a true arc θ1 from the curvature values (eq 5.8) is the chord slope, and exact too
    arc = kin.arc_points(20.0, L, 401)
    q_arc = kin.dh_from_shape(s, arc[:, 0], arc[:, 1], curvature=np.full(401, 20.0), theta1="curvature")
    assert q_arc.theta1 == pytest.approx(0.5 * (20.0 * 0.02 + 20.0 * 0.06), abs=1e-12)
    assert kin.dh_pose(q_arc.as_array()) == pytest.approx(kin.arc_pose(20.0, L), abs=1e-7)   # linear interp of P2, P4
    # under a tip force the mid-section is no arc: eq 5.8 then misplaces the end point
    q_loaded = kin.dh_from_shape(s, pts[:, 0], pts[:, 1], curvature=sol.curvature(s), theta1="curvature")
    assert np.hypot(*(kin.dh_pose(q_loaded.as_array())[:2] - sol.tip[:2])) > 1e-5


def test_workspace_within_limits_and_revolved():
    w = kin.dh_workspace(n=3)
    assert w.shape == (3 ** 7, 2)
    # every point lies within the reach of the longest chain: d1 + d2 + d3 + d4 + d5 maxima
    reach = sum(kin.TABLE_5_1_LIMITS[n][1] for n in ("d1", "d2", "d3", "d4", "d5"))
    assert np.all(np.hypot(*w.T) <= reach)
    w3 = kin.dh_workspace(n=2, revolve=4)
    assert w3.shape == (4 * 2 ** 7, 3)
    assert np.allclose(np.hypot(w3[:, 1], w3[:, 2]), np.tile(np.abs(kin.dh_workspace(n=2)[:, 1]), 4))


def test_bad_input():
    with pytest.raises(ValueError, match="q"):
        kin.dh_transform([1.0, 2.0])
    with pytest.raises(ValueError, match="length"):
        kin.arc_pose(1.0, 0.0)
    with pytest.raises(ValueError, match="arc_start"):
        kin.dh_from_shape(np.linspace(0, 0.065, 10), np.zeros(10), np.zeros(10), arc_start=0.07)
