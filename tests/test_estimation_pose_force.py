"""The full-pose force estimate (``slave.estimation.pose_force``) and its fusion with the angle method.

References: the PRB's closed-form small-load compliance (joint springs and lever arms, no
solver), and the simulated bench's ground truth (the rod solver's contact force), on the
nominal plant and on plants whose EI differs by ±20 % from the calibration's.
"""
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from shared.contract.targets import CommandKind, Mode
from shared.devices import TipObservation
from shared.models.prb3r import PRB3R
from shared.units import GF, MM
from sim.config import with_overrides
from sim.scenarios.runner import ClosedLoop
from sim.scenarios.setup import bench_with_wall, build_slave, calibration_for, default_bench
from sim.world import World
from slave.config import Estimation, SlaveConfig, with_overrides as slave_overrides
from slave.estimation import pose_force
from slave.estimation.model import CatheterModel


@pytest.fixture(scope="module")
def bench():
    cfg = bench_with_wall(default_bench(), 0.026)
    return cfg, calibration_for(cfg, verbose=False)


class _Map:
    """A handle map whose free angle is 0 everywhere (a straight tip)."""

    handle_range = (0.0, 0.021)

    def angle(self, handle, direction=None):
        return 0.0

    def step(self, handle, phi_prev):
        return 0.0


NOISE = pose_force.PoseNoise(tip_position=0.02 * MM, tip_angle=math.radians(0.1), free_angle=math.radians(0.05),
                             free_position=0.02 * MM)


def test_small_transverse_load_matches_the_closed_form_compliance():
    """Straight PRB 3R, a small tip force across it: the tip moves by F·Σ a_i²/k_i (a_i the
    lever arm from joint i to the tip, k_i its spring; no solver); the estimate reads F back
    from that position, and its σ is that compliance over the position's noise, 1/√(gᵀC⁻¹g)."""
    prb = PRB3R(0.065, 2.0e-3, rigid_tip=0.015)
    model = CatheterModel(SimpleNamespace(model=prb, handle_map=_Map()))
    l0, l1, l2, l3 = prb.link_lengths
    arms = np.array([l1 + l2 + l3, l2 + l3, l3])
    k = prb.stiffness
    f = 0.2 * GF
    tip = np.array([l0 + l1 + l2 + l3, f * np.sum(arms ** 2 / k), f * np.sum(arms / k)])
    est = pose_force.estimate(model, tip, 0.0, 0.01, 0.0, NOISE, 0.5 * math.pi)
    assert est.valid, est.reason
    assert est.force == pytest.approx(f, rel=0.01)
    g = np.array([0.0, np.sum(arms ** 2 / k)])
    cov = pose_force.residual_covariance(pose_force.free_tangent(model, 0.0, 0.01), NOISE)[:2, :2]
    assert est.sigma == pytest.approx(1 / math.sqrt(g @ np.linalg.solve(cov, g)), rel=0.02)
    # along the straight tip a force does not move it (to first order): flagged, not a guess
    est = pose_force.estimate(model, tip, 0.0, 0.01, 0.0, NOISE, 0.0)
    assert not est.valid and est.reason


def _pose(force: float, sigma: float, gain=(0.0, 0.0, 0.0), cov=None, valid: bool = True) -> pose_force.PoseForce:
    return pose_force.PoseForce(force, sigma, np.array(gain), np.eye(3) if cov is None else cov, 0.5, valid,
                                "" if valid else "misfit")


def test_fuse_is_inverse_variance_without_correlation_and_never_leaves_the_two():
    force, sigma, w = pose_force.fuse(0.12, 0.01, 0.0, _pose(0.10, 0.02))
    assert w == pytest.approx(0.01 ** 2 / (0.01 ** 2 + 0.02 ** 2))
    assert force == pytest.approx(0.12 + w * (0.10 - 0.12))
    assert sigma == pytest.approx(math.sqrt(1 / (1 / 0.01 ** 2 + 1 / 0.02 ** 2)))
    # a pose estimate that is not valid leaves the angle method's figures
    assert pose_force.fuse(0.12, 0.01, 0.0, _pose(0.10, 0.02, valid=False)) == (0.12, 0.01, 0.0)
    # correlated errors (the shared free-angle residual): c = slope·Kᵀ·C·e_φ enters the weight
    cov = np.diag([1.0, 1.0, 1.0])
    cov[0, 2] = cov[2, 0] = 0.5
    _, _, w_c = pose_force.fuse(0.12, 0.01, 0.01, _pose(0.10, 0.02, (0.01, 0.0, 0.0), cov))
    c = 0.01 * 0.01 * 0.5
    assert w_c == pytest.approx((0.01 ** 2 - c) / (0.01 ** 2 + 0.02 ** 2 - 2 * c))
    # so strong a correlation that the best combination would leave the interval: held at 0
    _, _, w_h = pose_force.fuse(0.12, 0.01, 1.0, _pose(0.10, 0.02, (0.02, 0.0, 0.0), cov))
    assert w_h == 0.0


def test_invalid_poses_are_flagged_with_the_reason(bench):
    cfg, cal = bench
    model = CatheterModel(cal)
    noise = pose_force.PoseNoise(0.04 * MM, math.radians(0.6), math.radians(0.3), 0.77 * MM)
    phi_free, normal = math.radians(60.0), math.radians(-90.0)
    free = pose_force.free_pose(model, phi_free, 0.018)
    est = pose_force.estimate(model, np.array([math.nan, math.nan, free[2]]), phi_free, 0.018, 0.0, noise, normal)
    assert not est.valid and "no tip position" in est.reason
    # the tip 10 mm off its free curve along the wall: no force along the normal explains it
    off = free.copy()
    off[0] += 10 * MM
    est = pose_force.estimate(model, off, phi_free, 0.018, 0.0, noise, normal)
    assert not est.valid and "misfit" in est.reason


def _press(cfg, cal, handle_mm: float, plant_ei_scale: float = 1.0, seed: int = 4):
    plant = with_overrides(cfg, {"catheter.ei": cfg.catheter.ei * plant_ei_scale}) if plant_ei_scale != 1 else cfg
    world = World(plant, seed=seed, handle0=0.014)
    world.force_sensor.bias()
    core = build_slave(world, plant, calibration=cal, overrides={"estimation.pose_fusion": True}, verbose=False)
    loop = ClosedLoop(world, core)
    loop.command(CommandKind.ENABLE)
    loop.run(6.0, lambda t: (Mode.HANDLE, handle_mm * 1e-3, False))
    rows = []
    for _ in range(30):
        loop.run(0.05, lambda t: (Mode.HANDLE, handle_mm * 1e-3, False))
        e = core.force_estimator.last
        rows.append((world.truth().force_magnitude, max(e.raw_force, 0.0), e.pose_force, e.pose_sigma, e.force,
                     e.pose_weight, e.valid, e.contact))
    return core, np.array(rows, dtype=float)


@pytest.mark.parametrize("ei_scale", [1.0, 0.8, 1.2])
def test_pose_estimate_and_fusion_against_the_rod_solver(bench, ei_scale):
    """A still press on the bench (the plant's EI as calibrated, or 20 % off): both estimates
    take part in the fusion, and the fused estimate is no further from the truth than the angle
    method alone by more than the camera's noise. On the calibrated plant the position
    estimate lies within 3 σ of the true force (its σ is honest); a plant 20 % stiffer or
    softer than the calibration biases both estimates alike (by about the EI's error: a model
    error their σ's do not carry), the position estimate no more than the angle method."""
    cfg, cal = bench
    core, r = _press(cfg, cal, 18.5, ei_scale)
    true, angle, pose, pose_sigma, fused, w, valid, contact = r.T
    assert valid.all() and contact.all() and true.min() > 5 * GF
    assert np.isfinite(pose).all()
    if ei_scale == 1.0:
        assert np.all(np.abs(pose - true) < 3 * pose_sigma)
    else:
        assert abs(np.mean(pose) - np.mean(true)) < 0.25 * np.mean(true)
        assert abs(np.mean(pose) - np.mean(true)) <= abs(np.mean(angle) - np.mean(true)) + 0.3 * GF
    assert np.all((w > 0.05) & (w < 0.95))
    err_angle = abs(np.mean(angle) - np.mean(true))
    err_fused = abs(np.mean(fused) - np.mean(true))
    noise = np.std(angle) / math.sqrt(len(angle))
    assert err_fused <= err_angle + max(3 * noise, 0.3 * GF)
    # an angle-only frame in contact (no tip position): the pose estimate is left out, counted
    # with its reason, and the estimate stays the angle method's and valid
    last = core.force_estimator.last
    e = core.force_estimator.update(TipObservation((math.nan, math.nan, last.measured_angle), last.stamp + 1 / 30))
    assert e.valid and e.pose_weight == 0.0 and "no tip position" in e.pose_reason
    assert e.force == pytest.approx(max(e.raw_force, 0.0))


def test_the_free_pose_error_the_config_carries_is_the_measured_one(bench):
    """``pose_free_position_sigma`` is what ``bench/pose_free_error.py`` measures on the
    calibration session's free-space frequency record (within 25 %); the wire drag's shift
    halves the free-pose prediction error there."""
    import json
    from sim.scenarios.calibration import recorded_session
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    try:
        import pose_free_error
    finally:
        sys.path.pop(0)
    cfg, cal = bench
    record = json.loads(recorded_session(cfg, verbose=False).read_text())["response_record"]
    figs = {}
    for drag in (True, False):
        rep = pose_free_error.replay(cal, record, drag)
        figs[drag] = pose_free_error.figures(rep, np.ones(len(rep["t"]), dtype=bool))
    sigma = Estimation().pose_free_position_sigma
    assert figs[True]["unexplained_rms_mm"] * MM == pytest.approx(sigma, rel=0.25)
    assert figs[True]["pos_rms_mm"] < 0.6 * figs[False]["pos_rms_mm"]


def test_pose_settings_are_validated():
    cfg = slave_overrides(SlaveConfig(), {"estimation.pose_fusion": "true"})
    assert cfg.estimation.pose_fusion is True
    assert SlaveConfig().estimation.pose_fusion is False
    with pytest.raises(ValueError, match="pose_max_misfit"):
        slave_overrides(SlaveConfig(), {"estimation.pose_max_misfit": 0.0})
    with pytest.raises(ValueError, match="pose_free_position_sigma"):
        slave_overrides(SlaveConfig(), {"estimation.pose_free_position_sigma": -1e-4})
