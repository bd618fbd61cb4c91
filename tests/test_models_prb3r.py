"""PRB 3R model (§3.2): kinematics, statics, sensorless inverse, full-pose estimate, bad input.
Accuracy against the exact elastica lives in test_models_prb3r_vs_elastica.py."""
import math

import numpy as np
import pytest

from shared.models.prb3r import SU_GAMMA, SU_K_THETA, PRB3R, inverse_kinematics
from shared.units import GF

L, EI, TIP = 0.065, 5.9e-4, 0.015
CATH = PRB3R(L, EI, rigid_tip=TIP)


def test_kinematics_eq_3_2_and_jacobian_by_finite_differences():
    m = PRB3R(2.0, 1.0, rigid_tip=0.5)
    th = np.array([0.3, -0.2, 0.7])
    g = np.array(SU_GAMMA) * 2.0
    x = g[0] + g[1] * math.cos(0.3) + g[2] * math.cos(0.1) + (g[3] + 0.5) * math.cos(0.8)
    y = g[1] * math.sin(0.3) + g[2] * math.sin(0.1) + (g[3] + 0.5) * math.sin(0.8)
    assert m.pose(th) == pytest.approx([x, y, 0.8], abs=1e-15)
    h = 1e-6
    fd = np.column_stack([(m.pose(th + h * e) - m.pose(th - h * e)) / (2 * h) for e in np.eye(3)])
    assert np.allclose(m.jacobian(th), fd, atol=1e-9)
    pts = m.joint_points(th)
    assert pts[-1] == pytest.approx([x, y])


def test_statics_is_an_equilibrium_k_theta_equals_jt_w():
    rng = np.random.default_rng(1)
    fx, fy = rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.4, 0.4, 50)
    mz = rng.uniform(0, 0.015, 50)
    th = CATH.statics(fx, fy, mz)
    tau = CATH.joint_torques(th, fx, fy, mz)
    assert np.allclose(CATH.stiffness * th, tau, atol=1e-12)          # eqs 3.3, 3.4
    assert np.all(np.linalg.eigvalsh(CATH.stability_hessian(th, fx, fy)) > 0)
    # warm start gives the same answer
    assert np.allclose(CATH.statics(fx, fy, mz, theta0=th + 0.05), th, atol=1e-12)


def test_pure_moment_bends_every_joint_by_m_over_k():
    mz = CATH.actuation_moment(math.radians(90))
    th = CATH.statics(0.0, 0.0, mz)
    assert th == pytest.approx(mz / CATH.stiffness, rel=1e-12)
    assert th.sum() == pytest.approx(math.radians(90), abs=1e-12)
    # Su's stiffnesses: sum of 1/k_theta is ~1, i.e. eq 2.20 M = EI·phi/L within 0.7 %
    assert CATH.actuation_moment(1.0) == pytest.approx(EI / L, rel=0.007)


def test_scalar_and_batch_agree():
    mz = CATH.actuation_moment(np.radians([30.0, 70.0, 110.0]))
    batch = CATH.forward(0.05, -0.2, mz)
    for i in range(3):
        assert CATH.forward(0.05, -0.2, float(mz[i])) == pytest.approx(batch[i], abs=1e-13)
    assert batch.shape == (3, 3)


@pytest.mark.parametrize("direction_deg", [-90.0, 180.0, "normal"])
def test_force_from_angle_inverts_its_own_forward_to_1e_9(direction_deg):
    phi_free = np.radians(np.linspace(30, 110, 9))[:, None]
    # a vertical wall load, one along -x, and one normal to the free tip pushing it back
    d = phi_free - math.pi / 2 if direction_deg == "normal" else math.radians(direction_deg)
    force = (np.array([5.0, 10, 20, 30, 40]) * GF)[None, :]
    mz = CATH.actuation_moment(phi_free)
    pose = CATH.forward(force * np.cos(d), force * np.sin(d), mz)
    got = CATH.force_from_angle(pose[..., 2], mz, d)
    assert np.max(np.abs(got - force)) < 1e-9
    # scalar path too
    d0 = float(np.broadcast_to(d, (9, 1))[3, 0])
    assert CATH.force_from_angle(float(pose[3, 2, 2]), float(mz[3, 0]), d0) == pytest.approx(force[0, 2], abs=1e-9)


def test_angle_sensitivity_matches_finite_difference_and_flags_axial_loads():
    mz = CATH.actuation_moment(math.radians(60))
    d = math.radians(-90)
    f, h = 0.2, 1e-7
    fd = (CATH.forward(h * 0 + (f + h) * math.cos(d), (f + h) * math.sin(d), mz)[2]
          - CATH.forward((f - h) * math.cos(d), (f - h) * math.sin(d), mz)[2]) / (2 * h)
    phi = CATH.forward(f * math.cos(d), f * math.sin(d), mz)[2]
    assert CATH.angle_sensitivity(phi, mz, d) == pytest.approx(fd, rel=1e-6)
    # a force almost along the tip barely turns it: the angle is a poor witness of it
    axial = CATH.angle_sensitivity(math.radians(60), mz, math.radians(60 + 180 - 15))
    assert abs(axial) < 0.1 * abs(CATH.angle_sensitivity(math.radians(60), mz, math.radians(-30)))


def test_force_from_angle_signed_near_free_angle():
    mz = CATH.actuation_moment(1.0)
    assert CATH.force_from_angle(1.0, mz, -math.pi / 2) == pytest.approx(0.0, abs=1e-12)
    # an angle slightly beyond the free angle needs a pull: the result is negative
    assert CATH.force_from_angle(1.02, mz, -math.pi / 2) < 0


def test_unreachable_angle_raises_naming_phi():
    mz = CATH.actuation_moment(math.radians(60))
    # a force along -y cannot turn the tip past -90 deg
    with pytest.raises(ValueError, match="phi"):
        CATH.force_from_angle(math.radians(-120), mz, -math.pi / 2)
    out = CATH.force_from_angle(np.radians([20.0, -120.0]), mz, -math.pi / 2, errors="nan")
    assert np.isfinite(out[0]) and np.isnan(out[1])


def test_buckling_is_refused_not_returned():
    m = PRB3R(1.0, 1.0)
    # the straight PRB under axial compression: stable below its critical load, not above
    assert m.forward(-1.0, 0.0, 0.0) == pytest.approx([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="buckling"):
        m.forward(-6.0, 0.0, 0.0)
    # with a small lateral load the bent, stable branch is found instead
    p = m.forward(-6.0, -0.05, 0.0)
    th = m.statics(-6.0, -0.05, 0.0)
    assert np.all(np.linalg.eigvalsh(m.stability_hessian(th, -6.0, -0.05)) > 0)
    assert p[2] < -0.5


def test_full_pose_estimate_recovers_force_and_flags_bad_poses():
    mz = CATH.actuation_moment(math.radians(80))
    f = np.array([0.05, -0.25])
    pose = CATH.forward(f[0], f[1], mz)
    est = CATH.estimate_force(pose, mz)
    assert est.ok, est.reason
    assert [est.fx, est.fy] == pytest.approx(f, abs=1e-7)
    # a pose no tip can reach (5 cm off the link circle) is flagged, not a huge force
    bad = pose + np.array([0.0, 0.05, 0.0])
    est = CATH.estimate_force(bad, mz)
    assert not est.ok and est.reason
    # no force: only the moment explains the pose
    est0 = CATH.estimate_force(CATH.forward(0.0, 0.0, mz), mz)
    assert est0.ok and est0.magnitude < 1e-7
    # the conditioning is reported; an ill-determined force is flagged, with the reason
    assert 1.0 <= est0.cond < 1e3
    strict = CATH.estimate_force(pose, mz, max_cond=1.0)
    assert not strict.ok and "condition" in strict.reason


def test_inverse_kinematics_reproduces_pose():
    th = np.array([0.2, 0.5, 0.3])
    m = PRB3R(L, EI, rigid_tip=TIP)
    got, reach = inverse_kinematics(m.gamma, L, m.pose(th), TIP)
    assert got == pytest.approx(th, abs=1e-12) and reach == pytest.approx(0.0)


@pytest.mark.parametrize("kwargs, name", [
    ({"length": 0.0}, "length"), ({"length": -1.0}, "length"), ({"ei": float("nan")}, "ei"),
    ({"gamma": (0.3, 0.3, 0.3, 0.3)}, "gamma"), ({"gamma": (0.5, 0.5)}, "gamma"),
    ({"k_theta": (1.0, -2.0, 1.0)}, "k_theta"), ({"rigid_tip": -0.01}, "rigid_tip"),
    ({"ei": True}, "ei"),
])
def test_constructor_rejects_bad_parameters(kwargs, name):
    args = {"length": L, "ei": EI, **kwargs}
    with pytest.raises(ValueError, match=name):
        PRB3R(**args)


def test_methods_reject_bad_input():
    with pytest.raises(ValueError, match="fx"):
        CATH.forward(float("nan"), 0.0, 0.0)
    with pytest.raises(ValueError, match="mz"):
        CATH.forward(np.zeros(3), 0.0, np.zeros(2))
    with pytest.raises(ValueError, match="theta"):
        CATH.pose([0.1, 0.2])
    with pytest.raises(ValueError, match="direction"):
        CATH.force_from_angle(1.0, 0.01, float("inf"))
    with pytest.raises(ValueError, match="phi"):
        CATH.force_from_angle("abc", 0.01, 0.0)
    with pytest.raises(ValueError, match="errors"):
        CATH.force_from_angle(1.0, 0.01, 0.0, errors="ignore")
    with pytest.raises(ValueError, match="pose"):
        CATH.estimate_force([0.0, 0.0], 0.01)


def test_su_defaults():
    m = PRB3R(1.0, 1.0)
    assert m.gamma == SU_GAMMA and m.k_theta == SU_K_THETA


def test_optimize_rejects_bad_samples():
    from shared.models.prb3r import optimize
    with pytest.raises(ValueError, match="samples"):
        optimize(np.zeros((5, 4)), L, EI)
    with pytest.raises(ValueError, match="samples"):
        optimize(np.zeros((2, 6)), L, EI)
    rows = np.zeros((4, 6))
    rows[1, 0] = float("nan")
    with pytest.raises(ValueError, match="samples"):
        optimize(rows, L, EI)
    with pytest.raises(ValueError, match="length"):
        optimize(np.zeros((4, 6)), -1.0, EI)


def test_optimize_recovers_a_prb_model_from_its_own_samples():
    # samples generated by a known PRB are explained exactly: same links, same springs
    truth = PRB3R(L, EI, gamma=(0.1, 0.4, 0.35, 0.15), k_theta=(3.0, 2.5, 2.2), rigid_tip=TIP)
    rows = []
    for pf in np.radians([20.0, 50.0, 80.0, 110.0]):
        mz = truth.actuation_moment(pf)
        for f in np.array([0.0, 5.0, 15.0, 30.0]) * GF:
            for d in (-math.pi / 2, pf - math.pi / 2):
                rows.append([f * math.cos(d), f * math.sin(d), mz, *truth.forward(f * math.cos(d), f * math.sin(d), mz)])
    m = optimize_fn(np.array(rows))
    assert m.gamma == pytest.approx(truth.gamma, abs=1e-9)
    assert m.k_theta == pytest.approx(truth.k_theta, rel=1e-6)
    assert m.report.tip_rmse < 1e-9


def optimize_fn(rows):
    from shared.models.prb3r import optimize
    return optimize(rows, L, EI, rigid_tip=TIP, refine=False)
