"""The slave's catheter model reads the actuation from the calibration's measured free
configuration (``prb.rest``) when the file has one, else from the tip-moment distribution."""
import math

import numpy as np
import pytest
from scipy.optimize import root

from shared.calibration import Calibration, PRBParams, RestTable, default_calibration
from slave.estimation.model import CatheterModel

# a free configuration whose bend moves from the base joint to the tip joint as it grows
PHI = np.radians([0.0, 30.0, 60.0, 100.0])
SHARES = np.array([[0.6, 0.3, 0.1], [0.6, 0.3, 0.1], [0.3, 0.4, 0.3], [0.1, 0.3, 0.6]])
TABLE = RestTable(tuple(PHI), tuple(map(tuple, SHARES * PHI[:, None])))


def _calibrations():
    base = default_calibration()
    measured = Calibration(base.catheter_id, base.geometry, base.ei,
                           PRBParams(base.prb.gamma, base.prb.k_theta, {"push": TABLE}), base.handle_map)
    return base, measured


def _equilibrium(model, rest, f, direction):
    """Joint angles about ``rest`` under |F| = f along ``direction``: scipy's root on the three
    joint equilibria k_i (Θ_i − Θ⁰_i) = (Jᵀ F)_i, the load stepped up from the rest shape."""
    th = np.array(rest, dtype=float)
    F = np.array([math.cos(direction), math.sin(direction), 0.0]) * f
    for lam in np.linspace(0.1, 1.0, 10):
        th = root(lambda t: model.stiffness * (t - rest) - model.jacobian(t).T @ (lam * F), th, tol=1e-13).x
    return th


def test_free_tip_follows_the_measured_free_configuration():
    base, measured = _calibrations()
    cm = CatheterModel(measured)
    phi = math.radians(80.0)
    rest = TABLE.at(phi, measured.prb.spread)
    assert np.allclose(cm.free_configuration(phi), rest)
    assert np.allclose(cm.free_tip(phi), measured.model.pose(rest), atol=1e-12)
    # the same chain bent by a tip moment puts the tip elsewhere
    assert np.linalg.norm(CatheterModel(base).free_tip(phi)[:2] - cm.free_tip(phi)[:2]) > 2e-3


@pytest.mark.parametrize("phi_free_deg, f, direction_deg", [(45.0, 0.15, -90.0), (80.0, 0.3, -150.0), (20.0, 0.1, -60.0)])
def test_force_is_read_about_the_measured_free_configuration(phi_free_deg, f, direction_deg):
    _, measured = _calibrations()
    cm = CatheterModel(measured)
    phi_free, direction = math.radians(phi_free_deg), math.radians(direction_deg)
    th = _equilibrium(measured.model, TABLE.at(phi_free, measured.prb.spread), f, direction)
    assert cm.force(float(th.sum()), phi_free, direction) == pytest.approx(f, rel=1e-6)


def test_without_a_measured_free_configuration_the_actuation_is_a_tip_moment():
    base, _ = _calibrations()
    cm = CatheterModel(base)
    phi_free, direction = math.radians(50.0), -math.pi / 2
    model = base.model
    mz = model.actuation_moment(phi_free)
    phi = float(model.forward(0.2 * math.cos(direction), 0.2 * math.sin(direction), mz)[2])
    assert cm.force(phi, phi_free, direction) == pytest.approx(0.2, rel=1e-6)


def test_free_configuration_follows_the_play_state_between_the_knob_branches():
    from shared.models.maps import HandleAngleMap, HysteresisMap
    base = default_calibration()
    push = HandleAngleMap.thesis_example()
    pull = HandleAngleMap(a=push.a, b=push.b, c=push.c + math.radians(8.0), d0=push.d0, handle_range=push.handle_range)
    pull_table = RestTable(tuple(PHI), tuple(map(tuple, SHARES[::-1] * PHI[:, None])))
    cal = Calibration(base.catheter_id, base.geometry, base.ei,
                      PRBParams(base.prb.gamma, base.prb.k_theta, {"push": TABLE, "pull": pull_table}),
                      HysteresisMap(push=push, pull=pull))
    cm = CatheterModel(cal)
    d = 0.015
    on_push, on_pull = cm.free_angle(d, 1), cm.free_angle(d, -1)
    spread = cal.prb.spread
    assert np.allclose(cm.free_configuration(on_push, d), TABLE.at(on_push, spread))
    assert np.allclose(cm.free_configuration(on_pull, d), pull_table.at(on_pull, spread))
    mid = 0.5 * (on_push + on_pull)
    blend = cm.free_configuration(mid, d)
    assert np.allclose(blend, 0.5 * (TABLE.at(mid, spread) + pull_table.at(mid, spread)))
    assert blend.sum() == pytest.approx(mid)
    # the force is read about that configuration
    th = _equilibrium(cal.model, blend, 0.2, -math.pi / 2)
    assert cm.force(float(th.sum()), mid, -math.pi / 2, d) == pytest.approx(0.2, rel=1e-6)


def test_the_wire_drag_shifts_the_free_configuration_with_the_free_angle_s_rate():
    """``prb.drag``: the rest angles move by rate·drag (the tip angle kept), and the force
    read about them changes with it; without the drag (or at rest) nothing changes."""
    _, measured = _calibrations()
    drag = (0.1, 0.03, -0.13)
    dragged = Calibration(measured.catheter_id, measured.geometry, measured.ei,
                          PRBParams(measured.prb.gamma, measured.prb.k_theta, measured.prb.rest, drag),
                          measured.handle_map)
    cm, plain = CatheterModel(dragged), CatheterModel(measured)
    phi, rate = math.radians(45.0), -0.8
    shifted = cm.free_configuration(phi, None, rate)
    assert np.allclose(shifted, plain.free_configuration(phi) + rate * np.array(drag))
    assert shifted.sum() == pytest.approx(phi)
    assert np.allclose(cm.free_configuration(phi), plain.free_configuration(phi))
    direction, f = math.radians(-150.0), 0.05            # a force along the tip's axis: the shape matters
    th = _equilibrium(measured.model, shifted, f, direction)
    assert cm.force(float(th.sum()), phi, direction, None, rate) == pytest.approx(f, rel=1e-6)
    assert abs(plain.force(float(th.sum()), phi, direction) - f) > 0.2 * f


@pytest.mark.parametrize("axis_deg", [-90.0, -150.0, 0.0])
def test_a_normal_shift_stays_on_the_monotonic_stretch_of_the_free_tip_path(axis_deg):
    """The free tip's position along an axis first grows then turns back as the catheter bends;
    a shift is read on the stretch around the start angle, which must be monotonic up to its ends
    (a point past the turn makes the interpolation wrong near it)."""
    cm = CatheterModel(_calibrations()[1])
    axis = math.radians(axis_deg)
    cm.prepare_normal_tables(axis)
    phis, pn = cm._normal_table(axis)
    slopes, los, his = cm._monotonic_runs(axis)
    turns = np.flatnonzero(np.diff(np.sign(np.diff(pn))) != 0)
    for i in range(1, len(phis)):
        d = np.diff(pn[los[i]:his[i] + 1])
        assert los[i] <= i - 1 and his[i] >= i and np.all(np.sign(d) == slopes[i]), i
        assert (los[i] == 0 or np.sign(pn[los[i]] - pn[los[i] - 1]) != slopes[i]) and \
               (his[i] == len(phis) - 1 or np.sign(pn[his[i] + 1] - pn[his[i]]) != slopes[i])  # maximal
    # and the shift itself, checked by the free tip's own position on both sides of a turn
    for i in (turns[:1] + 1).tolist() + [5, len(phis) // 2]:
        phi0 = float(phis[i]) + 1e-4
        for shift in (-0.4e-3, 0.4e-3):
            phi = cm.angle_for_normal_shift(phi0, shift, axis)
            if phi not in (float(phis[los[i]]), float(phis[his[i]])):  # not clamped at the stretch's end
                assert cm.normal_position(phi, axis) - cm.normal_position(phi0, axis) == pytest.approx(shift, abs=2e-6)
