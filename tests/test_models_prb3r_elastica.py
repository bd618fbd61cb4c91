"""PRB 3R against the exact elastica (§3.2-3.4): Su's accuracy, the parameter search,
and the sensorless force estimate on a 7-Fr catheter.

The straight-beam check uses the closed-form integrals of the reference module. The
catheter checks use ``shared.models.beam`` as the exact elastica: it is itself held to
1e-5·L of the independent solve_bvp reference in test_models_beam.py."""
import math

import numpy as np
import pytest

from shared.calibration import default_calibration
from shared.models import beam
from shared.models.prb3r import PRB3R, optimize
from shared.units import GF
from test_models_elastica_ref import quadrature_vertical

L, EI, TIP = 0.065, 5.9e-4, 0.015           # 7-Fr: 65 mm flexing section + 15 mm rigid ablation tip


def test_su_prb3r_within_2_percent_of_L_for_vertical_forces_up_to_10():
    m = PRB3R(1.0, 1.0)
    worst = 0.0
    for alpha2 in np.linspace(0.25, 10.0, 12):
        dv, dh, _ = quadrature_vertical(alpha2)
        tip = m.forward(0.0, -alpha2, 0.0)
        worst = max(worst, math.hypot(tip[0] - (1 - dh), tip[1] + dv))
    assert worst <= 0.02


def _samples(length, ei, rigid_tip, phi_free, forces, directions):
    """Rows (fx, fy, mz, x, y, φ) of exact-elastica tip poses: the tip bent by the moment of
    eq 2.20, then loaded."""
    rows = []
    for pf in phi_free:
        mz = beam.moment_for_angle(pf, length, ei)
        for f in forces:
            for d in directions(pf):
                fx, fy = f * math.cos(d), f * math.sin(d)
                rows.append([fx, fy, mz, *beam.tip_pose(length, ei, fx, fy, mz, rigid_tip=rigid_tip)])
    return np.array(rows)


def _tip_rmse(model, rows):
    p = model.forward(rows[:, 0], rows[:, 1], rows[:, 2])
    return float(np.sqrt(np.mean(np.sum((p[:, :2] - rows[:, 3:5]) ** 2, axis=1))))


def test_optimize_beats_su_on_held_out_elastica_samples():
    def dirs(pf):
        return [-math.pi / 2, pf - math.pi / 2]         # vertical, and normal to the bent tip
    train = _samples(1.0, 1.0, 0.0, np.radians(np.linspace(0, 120, 7)), [0.0, 0.5, 1, 2, 4, 6, 8, 10], dirs)
    held_out = _samples(1.0, 1.0, 0.0, np.radians(np.linspace(5, 115, 6)), [0.3, 1.5, 3, 5, 7, 9], dirs)
    m = optimize(train, 1.0, 1.0)
    su = PRB3R(1.0, 1.0)
    # outcome: a lower tip error than Su's on held-out samples (at the time of writing
    # 0.0101·L against 0.0126·L, with link factors one 0.05 grid step from Su's in each)
    assert _tip_rmse(m, held_out) < 0.85 * _tip_rmse(su, held_out)
    assert m.report.criterion == "k_consistency+refined"
    # the pure §3.4 pick is available too, with its own k_init/k_fin
    pure = optimize(train, 1.0, 1.0, refine=False)
    assert pure.report.criterion == "k_consistency" and pure.report.k_init is not None
    assert pure.gamma == pure.report.thesis_gamma


def _force_errors(model, phi_free_deg, forces_gf, direction):
    worst = 0.0
    for pf in np.radians(phi_free_deg):
        d = direction(pf)
        mz_true = beam.moment_for_angle(pf, L, EI)
        for f in np.asarray(forces_gf) * GF:
            phi = beam.tip_pose(L, EI, f * math.cos(d), f * math.sin(d), mz_true, rigid_tip=TIP)[2]
            est = model.force_from_angle(phi, model.actuation_moment(pf), d)
            worst = max(worst, abs(est - f) / f)
    return worst


DIRECTIONS = {"vertical": lambda pf: -math.pi / 2, "tip normal": lambda pf: pf - math.pi / 2,
              "along -x": lambda pf: math.pi}


@pytest.fixture(scope="module")
def fitted_catheter():
    """PRB parameters of the 7-Fr catheter by prb3r.optimize on exact-elastica samples (free
    angles 20-115°, forces 0-44 gf, three directions), refined for the sensorless estimate
    (objective="force": relative error of force_from_angle on the training rows)."""
    train = _samples(L, EI, TIP, np.radians(np.linspace(20, 115, 8)), np.array([0, 3, 7, 12, 20, 28, 36, 44]) * GF,
                     lambda pf: [f(pf) for f in DIRECTIONS.values()])
    return optimize(train, L, EI, rigid_tip=TIP, objective="force")


@pytest.mark.parametrize("name", list(DIRECTIONS))
def test_force_from_angle_recovers_5_to_40_gf_within_3_percent(fitted_catheter, name):
    worst = _force_errors(fitted_catheter, np.linspace(30, 110, 9), [5, 10, 20, 30, 40], DIRECTIONS[name])
    assert worst <= 0.03, f"{name}: worst relative error {worst:.4f}"


def test_default_calibration_prb_is_the_fitted_one():
    cal = default_calibration()
    m = cal.model
    for name, direction in DIRECTIONS.items():
        assert _force_errors(m, [30, 70, 110], [5, 20, 40], direction) <= 0.03, name


def test_default_calibration_records_what_optimize_returns(fitted_catheter):
    prb = default_calibration().prb
    assert fitted_catheter.gamma == pytest.approx(prb.gamma, abs=1e-9)
    assert fitted_catheter.k_theta == pytest.approx(prb.k_theta, abs=1e-4)
