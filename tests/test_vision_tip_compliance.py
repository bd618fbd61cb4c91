"""Force index from the tip compliance (slave.vision.tip_compliance), checked against the
simulator's discrete elastic rod (an independent model: its own energy, solved by Newton, with
the base springs and a wall) and on rendered frames against the simulator's true contact force."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from shared.units import GF
from slave.vision import placement
from slave.vision.force_index import ForceRangeClassifier, force_range_of_newtons
from slave.vision.tip_compliance import (ComplianceBasis, ShapeView, TipCompliance, compliance_basis, compliance_force_index,
                                         cross_validated_posteriors)

rod_mod = pytest.importorskip("sim.rod")
actuation = pytest.importorskip("sim.actuation")
sim_config = pytest.importorskip("sim.config")

FLEX, TIP, EI, K_ROT, K_SLIP = 0.065, 0.015, 2e-3, 0.2, 300.0


@pytest.fixture(scope="module")
def rod():
    return rod_mod.Rod(FLEX, EI, 40, tip_length=TIP, base_rot_stiffness=K_ROT, base_slip_stiffness=K_SLIP)


def _view(rod, q) -> ShapeView:
    """What a camera at the sheath exit (x = 0) sees of the rod: the part outside the sheath,
    sampled every 0.5 mm of arc length from there, and the tip pose."""
    pts = rod.centerline(q)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    fine = np.arange(0.0, s[-1], 0.02e-3)
    x, y = np.interp(fine, s, pts[:, 0]), np.interp(fine, s, pts[:, 1])
    i0 = int(np.argmax(x >= 0.0))
    s_img = fine[i0:] - fine[i0]
    grid = np.append(np.arange(0.0, s_img[-1], 0.5e-3), s_img[-1])
    return ShapeView(grid * 1e3, np.interp(grid, s_img, x[i0:]) * 1e3, np.interp(grid, s_img, y[i0:]) * 1e3,
                     rod.tip_pose(q))


def _wall(point: np.ndarray, n: np.ndarray, k: float = 100.0):
    """A frictionless linear-spring wall through ``point`` with outward normal ``n``."""
    def load(P):
        pen = float((point - P) @ n)
        if pen <= 0.0:
            return np.zeros(2), np.zeros((2, 2))
        return k * pen * n, -k * np.outer(n, n)
    return load


def _pressed(rod, bend_deg: float, slip0: float, penetration: float, tilt: float):
    """(basis, true force N) of the rod bent by ``bend_deg`` and pressed on a wall set
    ``penetration`` m past its free tip, the wall normal tilted by ``tilt`` rad from the tip axis."""
    cath = sim_config.load_bench_config().catheter
    alpha = actuation.joint_weights(rod.s_joint, rod.cell, cath) * math.radians(bend_deg)
    free = rod.solve(alpha, slip0=slip0)
    back = free.tip[2] + math.pi + tilt
    n = np.array([math.cos(back), math.sin(back)])
    loaded = rod.solve(alpha, _wall(free.tip[:2] + penetration * n, n), q0=free.q, slip0=slip0)
    assert loaded.converged
    return compliance_basis(_view(rod, loaded.q), _view(rod, free.q), FLEX, TIP), loaded.force


CASES = [(bend, slip0, pen, tilt) for bend, slip0 in ((20.0, -3e-3), (50.0, -4e-3), (90.0, -6e-3))
         for pen in (1e-3, 4e-3, 8e-3) for tilt in (-0.4, 0.0)]


def test_force_from_the_shape_change_of_an_elastic_rod_on_a_wall(rod):
    # the rod's own compliances: the force the tip pose change implies is the wall's force
    c = TipCompliance(1.0 / K_SLIP, 1.0 / K_ROT, 1.0 / EI)
    for case in CASES:
        basis, f = _pressed(rod, *case)
        f_hat = c.force(basis)
        assert np.hypot(*(f_hat - f)) < 0.012 * np.hypot(*f) + 0.05 * GF, case     # tips move 1-14 mm, 1-14°
        assert compliance_force_index(basis, c) == pytest.approx(np.hypot(*f_hat))


def test_compliances_fitted_from_known_forces_are_the_rods(rod):
    pressed = [_pressed(rod, *case) for case in CASES]
    c = TipCompliance.fit([b for b, _ in pressed], np.array([f for _, f in pressed]))
    assert c.ei == pytest.approx(EI, rel=0.02)
    assert 1.0 / c.rotation == pytest.approx(K_ROT, rel=0.02)
    assert 1.0 / c.slip == pytest.approx(K_SLIP, rel=0.02)
    # one sample the model does not describe (its tip pose change 3 mm off) does not bend the fit
    b0, f0 = pressed[4]
    spoiled = [(ComplianceBasis(b0.change + np.array([3e-3, -2e-3, 0.02]), b0.G), f0)] + pressed[:4] + pressed[5:]
    c = TipCompliance.fit([b for b, _ in spoiled], np.array([f for _, f in spoiled]))
    assert c.ei == pytest.approx(EI, rel=0.03) and 1.0 / c.rotation == pytest.approx(K_ROT, rel=0.03)


def test_cross_validated_ranges_match_those_of_the_true_force(rod):
    rng = np.random.default_rng(3)
    pressed = [_pressed(rod, rng.uniform(20, 90), -rng.uniform(3e-3, 8e-3), rng.uniform(0.3e-3, 10e-3),
                        -rng.uniform(0, math.radians(25))) for _ in range(60)]
    bases, forces = [b for b, _ in pressed], np.array([f for _, f in pressed])
    ranges = force_range_of_newtons(np.hypot(forces[:, 0], forces[:, 1]))
    assert np.all(np.bincount(ranges, minlength=3) >= 8)
    folds = placement.folds(len(ranges))
    post, lam, fits = cross_validated_posteriors(bases, forces, ranges, folds)
    assert len(fits) == 2 and all(f.ei == pytest.approx(EI, rel=0.03) for f in fits)
    np.testing.assert_allclose(lam, np.hypot(forces[:, 0], forces[:, 1]), atol=0.3 * GF, rtol=0.01)
    # the Gaussians on the true force, the same folds: the index classifies as the force itself would
    true_pred = np.zeros(len(ranges), dtype=int)
    mag = np.hypot(forces[:, 0], forces[:, 1])
    for train, test in folds:
        true_pred[test] = ForceRangeClassifier.fit(mag[train], ranges[train]).predict(mag[test])
    assert np.mean(post.argmax(axis=1) == true_pred) >= 0.95
    np.testing.assert_allclose(post.sum(axis=1), 1.0)


def test_index_on_rendered_frames_against_the_simulated_contact_force():
    cs = pytest.importorskip("sim.calibration_session")
    cfg = sim_config.load_bench_config()
    plan = replace(cs.EXPERIMENT_PLAN, loaded_handles_mm=(12.0, 15.0, 18.0, 21.0), samples_per_handle=6)
    samples = cs.force_index_samples(cfg, plan=plan, seed=4, frames=1)
    c = cfg.catheter
    bases = [compliance_basis(s["view"], s["free_view"], c.flex_length, c.tip_length) for s in samples]
    measured = np.array([s["force"] for s in samples])
    truth = np.array([s["truth_force"] for s in samples])
    fit = TipCompliance.fit(bases[0::2], measured[0::2])                # calibrated on the even samples
    assert fit.ei == pytest.approx(c.ei, rel=0.05)
    assert 1.0 / fit.rotation == pytest.approx(c.base_rot_stiffness, rel=0.1)
    assert 1.0 / fit.slip == pytest.approx(c.base_slip_stiffness, rel=0.1)
    est = np.array([fit.force(b) for b in bases[1::2]])                 # tested on the odd ones
    err_gf = np.hypot(*(est - truth[1::2]).T) / GF
    assert np.sqrt(np.mean(err_gf ** 2)) < 1.0 and err_gf.max() < 2.5
    assert np.hypot(*truth[1::2].T).max() / GF > 40.0                   # the excessive range was reached


def test_marker_track_gives_the_rigid_tip_end():
    world_mod = pytest.importorskip("sim.world")
    from slave.vision.markers import track_markers_detailed
    cfg = sim_config.load_bench_config()
    world = world_mod.World(cfg, seed=2, handle0=0.018)
    img, _ = world.render()
    cam, c = cfg.camera, cfg.catheter
    pose = track_markers_detailed(img, cam.mm_per_px, cam.base_px).tip_pose(c.tip_length, c.marker_offsets[1])
    tip = np.array(world.truth().tip)
    assert np.hypot(*(pose[:2] - tip[:2])) < 0.05e-3 and abs(pose[2] - tip[2]) < math.radians(0.3)
    blank = np.full_like(img, 200)
    assert track_markers_detailed(blank, cam.mm_per_px, cam.base_px).tip_pose(c.tip_length, 0.011) is None


def test_bad_input_is_refused_with_the_parameter_named(rod):
    s = np.arange(0.0, 80.0, 0.5)
    with pytest.raises(ValueError, match="s_mm"):
        ShapeView(s, s[:-1], s, np.zeros(3))
    with pytest.raises(ValueError, match="tip"):
        ShapeView(s, s, s, np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        ShapeView(s, s * np.nan, s, np.zeros(3))
    with pytest.raises(ValueError, match="tips"):
        ShapeView.mean_of([type("C", (), {"s_mm": s, "x_mm": s, "y_mm": s})()], [None, np.full(3, np.nan)])
    view = ShapeView(s, s, 0 * s, np.array([0.08, 0.0, 0.0]))
    with pytest.raises(ValueError, match="flex_length"):
        compliance_basis(view, view, -1.0, TIP)
    basis, f = _pressed(rod, *CASES[3])
    with pytest.raises(ValueError, match="forces"):
        TipCompliance.fit([basis, basis], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="bending"):
        TipCompliance.fit([basis, basis], np.array([f, f]) * 0.0)
    with pytest.raises(ValueError, match="rotation"):
        TipCompliance(1e-3, -1.0, 500.0)


def test_force_index_study_reports_both_indices_beside_each_other():
    cs = pytest.importorskip("sim.calibration_session")
    cfg = sim_config.load_bench_config()
    plan = replace(cs.EXPERIMENT_PLAN, loaded_handles_mm=(12.0, 16.5, 21.0), samples_per_handle=12)
    samples = cs.force_index_samples(cfg, plan=plan, seed=5, frames=1, method="trace")
    r = cs.force_index_study(samples, cfg.catheter.flex_length, cfg.catheter.tip_length)
    assert r["n"] == 36 and sum(r["n_per_range"]) == 36 and min(r["n_per_range"]) >= 4
    c = r["compliance"]
    for P in (c["confusion"], c["confusion_bounds"], r["confusion"]):
        P = np.array(P)
        assert P.shape == (3, 3) and np.allclose(P[np.array(r["n_per_range"]) > 0].sum(axis=1), 1.0)
    # λ_C read against the range bounds puts each sample in its measured force's range
    # (cross-validated, so the compliances never saw the sample)
    counts = np.array(r["n_per_range"])
    correct = np.sum(np.diag(np.array(c["confusion_bounds"])) * counts)
    assert correct >= 0.9 * counts.sum()
    assert c["force_rmse_gf"] < 1.5 and len(c["folds"]) == 2
