"""Large-deflection beam (§2.3) against independent exact elastica references."""
import math

import numpy as np
import pytest
from scipy import optimize, special

from shared.models import beam
from test_models_elastica_ref import BISSHOPP_DRUCKER, bvp_tip, quadrature_vertical

L, EI, TIP = 0.065, 5.9e-4, 0.015


@pytest.mark.parametrize("alpha2", [0.5, 1.0, 2.5, 5.0, 7.5, 10.0])
def test_vertical_tip_force_matches_closed_form_integrals(alpha2):
    dv, dh, Phi = quadrature_vertical(alpha2)
    tip = beam.tip_pose(1.0, 1.0, fy=-alpha2)
    assert abs(tip[1] + dv) <= 1e-5 and abs(1.0 - tip[0] - dh) <= 1e-5
    assert tip[2] == pytest.approx(-Phi, abs=1e-8)
    if alpha2 in BISSHOPP_DRUCKER:
        bd_v, bd_h = BISSHOPP_DRUCKER[alpha2]
        assert (-tip[1], 1.0 - tip[0]) == pytest.approx((bd_v, bd_h), abs=6e-5)


# (F L²/EI, direction, mz L/EI, kappa0 L, rigid_tip/L): vertical, axial along the bent tip
# (n = -cot Φ), arbitrary in-plane directions, initial curvature and end moments
CASES = [
    (10.0, -math.pi / 2, 0.0, 0.0, 0.0),
    (10.0, 0.3, 0.0, 0.0, 0.0),
    (6.0, -math.pi / 2, 1.5, 0.0, 0.0),
    (6.0, -math.pi / 2, 0.0, 1.5, 0.0),
    (10.0, -2.5, 2.0, 0.0, 0.0),
    (3.0, math.pi + 1.2, 1.2, 0.0, 0.0),            # along the bent tip, compressive
    (8.0, 1.2, 0.0, 1.2, 0.0),                      # along the bent tip, tensile
    (10.0, 2.0, 0.5, 1.0, 0.0),
    (4.0, -math.pi / 2, 1.5, 0.0, TIP / L),         # the catheter: rigid tip beyond the flex
    (9.0, math.pi, 1.0, 0.0, TIP / L),
    (0.0, 0.0, 2.2, 0.0, TIP / L),
    (3.0, math.pi, 2.27, 0.0, TIP / L),             # free angle 130 deg, the top of the range
    (3.0, -math.pi / 2, 2.27, 0.0, TIP / L),        # ... pushed down, the tip curls over
    (5.0, 2.27 - math.pi / 2, 2.27, 0.0, TIP / L),  # ... pushed back along its normal
    (2.0, -math.pi / 2, 2.27, 0.0, 0.0),
]


@pytest.mark.parametrize("f, theta, m, k0, lam", CASES)
def test_tip_pose_within_1e_5_L_of_bvp_reference(f, theta, m, k0, lam):
    F = f * EI / L ** 2
    args = dict(fx=F * math.cos(theta), fy=F * math.sin(theta), mz=m * EI / L, kappa0=k0 / L,
                rigid_tip=lam * L)
    ref = bvp_tip(L, EI, **args)
    got = beam.tip_pose(L, EI, **args)
    assert np.hypot(*(got[:2] - ref[:2])) <= 1e-5 * L
    assert got[2] == pytest.approx(ref[2], abs=1e-6)


def test_pure_moment_gives_a_circle_and_both_bending_approaches_agree():
    phi = math.radians(120)
    tip_m = beam.bent_tip_pose(L, EI, phi, approach="moment")
    R = L / phi
    assert tip_m == pytest.approx([R * math.sin(phi), R * (1 - math.cos(phi)), phi], abs=1e-12)
    # eq 2.12: only κ0 + Mz/EI enters, so curvature and moment approaches agree under load too
    for fx, fy in ((0.0, -0.3), (0.1, 0.2), (-0.2, -0.1)):
        a = beam.bent_tip_pose(L, EI, phi, fx, fy, approach="curvature")
        b = beam.bent_tip_pose(L, EI, phi, fx, fy, approach="moment")
        assert a == pytest.approx(b, abs=1e-12)
    assert beam.moment_for_angle(phi, L, EI) == pytest.approx(EI * phi / L)      # eq 2.20


def test_shape_and_curvature_of_solution():
    sol = beam.solve(L, EI, fy=-0.2, mz=beam.moment_for_angle(1.2, L, EI), rigid_tip=TIP)
    pts = sol.shape(201)
    assert pts[0] == pytest.approx([0.0, 0.0], abs=1e-15)
    flex_end = sol.tip[:2] - TIP * np.array([math.cos(sol.tip[2]), math.sin(sol.tip[2])])
    assert pts[-1] == pytest.approx(flex_end, abs=1e-12)
    seg = np.hypot(*np.diff(pts, axis=0).T).sum()
    assert seg == pytest.approx(L, rel=1e-4)                                # inextensible
    # bending moment at the flex end equals tip moment + rigid-tip lever (eq 2.12)
    phiL = sol.tip[2]
    m_end = beam.moment_for_angle(1.2, L, EI) + TIP * (-0.2 * math.cos(phiL))
    assert EI * sol.curvature(L) == pytest.approx(m_end, rel=1e-8)


def test_straight_beam_buckles_at_the_euler_load():
    crit = math.pi ** 2 / 4                              # PL²/EI of a clamped-free column
    assert beam.tip_pose(1.0, 1.0, fx=-0.97 * crit) == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    with pytest.raises(ValueError, match="buckling"):
        beam.tip_pose(1.0, 1.0, fx=-1.03 * crit)
    # with a tiny lateral imperfection the post-buckled, stable branch is returned; compare
    # with the column elastica in elliptic integrals: P/P_cr = (2K(k)/π)², k = sin(α/2),
    # tip at x/L = 2E(k)/K(k) − 1, |y|/L = 2k/K(k)
    ratio = 1.5
    m = optimize.brentq(lambda m: 2 * special.ellipk(m) / math.pi - math.sqrt(ratio), 1e-9, 0.999)
    k, K, E = math.sqrt(m), special.ellipk(m), special.ellipe(m)
    tip = beam.tip_pose(1.0, 1.0, fx=-ratio * crit, fy=-1e-7)
    assert tip == pytest.approx([2 * E / K - 1, -2 * k / K, -2 * math.asin(k)], abs=1e-5)


@pytest.mark.parametrize("f, theta, m, lam", [(2.0, -math.pi / 2, 1.5, 0.0), (2.5, -math.pi / 2, 1.2, TIP / L),
                                              (4.0, math.pi, 1.0, TIP / L), (10.0, -math.pi / 2, 0.0, 0.0)])
def test_inverse_recovers_force_from_reference_angle(f, theta, m, lam):
    F = f * EI / L ** 2
    ref = bvp_tip(L, EI, F * math.cos(theta), F * math.sin(theta), m * EI / L, rigid_tip=lam * L)
    got = beam.force_from_angle(ref[2], L, EI, theta, mz=m * EI / L, rigid_tip=lam * L)   # eq 4.4
    assert got == pytest.approx(F, rel=1e-6)


def test_inverse_out_of_range_names_phi():
    with pytest.raises(ValueError, match="phi"):
        beam.force_from_angle(math.radians(-100), 1.0, 1.0, -math.pi / 2)      # past the force line
    with pytest.raises(ValueError, match="phi"):
        beam.force_from_angle(float("nan"), 1.0, 1.0, -math.pi / 2)


@pytest.mark.parametrize("kwargs, name", [
    ({"length": 0.0}, "length"), ({"length": -0.1}, "length"), ({"ei": 0.0}, "ei"),
    ({"ei": float("inf")}, "ei"), ({"fx": float("nan")}, "fx"), ({"fy": [1.0, 2.0]}, "fy"),
    ({"mz": "x"}, "mz"), ({"kappa0": float("nan")}, "kappa0"), ({"rigid_tip": -1e-3}, "rigid_tip"),
])
def test_bad_input_names_the_parameter(kwargs, name):
    args = {"length": L, "ei": EI, **kwargs}
    with pytest.raises(ValueError, match=name):
        beam.tip_pose(**args)
    with pytest.raises(ValueError, match="approach"):
        beam.bent_tip_pose(L, EI, 1.0, approach="spline")
