"""PRB 3R parameter search (thesis §3.4), exposed as ``prb3r.optimize``.

From samples of tip loads and the tip poses they produced, find the link factors γ0..γ3 and
the normalised spring stiffnesses k_θ1..k_θ3 of a ``PRB3R``: the thesis' search over a link
grid by the consistency of pure-moment and loaded stiffness estimates, then (by default) a
refinement on the pose misfit.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize as _sciopt

from shared.models._check import finite_array, non_negative, positive, vector
from shared.models.prb3r import PRB3R


@dataclass(frozen=True)
class OptimizeReport:
    """What ``optimize`` found (normalised stiffnesses are k·L/EI)."""

    gamma: tuple[float, float, float, float]
    k_theta: tuple[float, float, float]
    k_init: tuple[float, float, float] | None
    k_fin: tuple[float, float, float] | None
    criterion: str
    """``k_consistency`` (thesis §3.4: min ‖k_init − k_fin‖) or ``tip_error`` (fallback when
    the samples lack either pure-moment or loaded rows), with ``+refined`` after stage 2."""
    score: float
    tip_rmse: float
    """Tip position RMSE (m) of the returned model on the samples."""
    angle_rmse: float
    """Tip angle RMSE (rad) of the returned model on the samples."""
    n_samples: int
    n_candidates: int
    load_ratio_bins: list = field(default_factory=list)
    thesis_gamma: tuple[float, float, float, float] | None = None
    """The link set the §3.4 criterion alone ranks first (equal to ``gamma`` unless refined)."""


def inverse_kinematics(gamma, length: float, pose, rigid_tip: float = 0.0, both: bool = False):
    """Joint angles Θ (..., 3) placing the 3R chain (link factors ``gamma``) at tip ``pose``
    (..., 3) = [x, y, φ]; of the two elbow solutions the one with least Σ Θ² (a bending
    beam does not zig-zag). Returns (theta, reach_error): where the wrist point is out of
    reach the chain is stretched towards it and ``reach_error`` (m) says by how much.
    With ``both`` it returns (theta_elbow_a, theta_elbow_b, reach_error)."""
    g = np.asarray(gamma, dtype=float)
    p = np.asarray(pose, dtype=float)
    L = float(length)
    l0, l1, l2 = g[..., 0] * L, g[..., 1] * L, g[..., 2] * L
    l3 = g[..., 3] * L + rigid_tip
    wx = p[..., 0] - l3 * np.cos(p[..., 2]) - l0
    wy = p[..., 1] - l3 * np.sin(p[..., 2])
    d = np.hypot(wx, wy)
    d_c = np.clip(d, np.abs(l1 - l2) + 1e-15, l1 + l2)
    reach_error = np.abs(d - d_c)
    cos2 = np.clip((d_c ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2), -1.0, 1.0)
    base = np.arctan2(wy, wx)
    branches = []
    for sign in (1.0, -1.0):
        t2 = sign * np.arccos(cos2)
        t1 = base - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
        t3 = p[..., 2] - t1 - t2
        branches.append(np.stack(np.broadcast_arrays(t1, t2, t3), axis=-1))
    if both:
        return branches[0], branches[1], reach_error
    pick = (branches[1] ** 2).sum(-1) < (branches[0] ** 2).sum(-1)
    return np.where(pick[..., None], branches[1], branches[0]), reach_error


def _gamma_grid(step: float, lo: float, hi: float) -> np.ndarray:
    n = int(round(1.0 / step))
    if abs(n * step - 1.0) > 1e-9:
        raise ValueError(f"step must divide 1, got {step!r}")
    ilo, ihi = int(math.ceil(lo / step - 1e-9)), int(math.floor(hi / step + 1e-9))
    rows = [c for c in itertools.product(range(ilo, ihi + 1), repeat=3)
            if ilo <= n - sum(c) <= ihi]
    grid = np.array([(*c, n - sum(c)) for c in rows], dtype=float) * step
    if grid.size == 0:
        raise ValueError("gamma bounds admit no link set summing to 1")
    return grid


def _sample_torques(gamma, length, theta, loads, rigid_tip):
    """τ_i = Jᵀw per sample (eq 3.3) for every candidate gamma: (G, N, 3)."""
    g = gamma[:, None, :]
    l1, l2 = g[..., 1] * length, g[..., 2] * length
    l3 = g[..., 3] * length + rigid_tip
    fx, fy, mz = loads[None, :, 0], loads[None, :, 1], loads[None, :, 2]
    c = np.cumsum(theta, axis=-1)
    a = [li * (fy * np.cos(c[..., i]) - fx * np.sin(c[..., i])) for i, li in enumerate((l1, l2, l3))]
    t3 = a[2] + mz
    t2 = t3 + a[1]
    t1 = t2 + a[0]
    return np.stack([t1, t2, t3], axis=-1)


def _lsq_stiffness(tau, theta, mask):
    """k_i minimising Σ (τ_i − k_i Θ_i)² over the masked samples (eq 3.4), (G, 3)."""
    w = mask[None, :, None]
    num = (tau * theta * w).sum(axis=1)
    den = (theta ** 2 * w).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / den, np.nan)


def _pose_misfit(model: PRB3R, loads, poses, weights=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Residuals [w_x(x−x̂)/L, w_y(y−ŷ)/L, w_φ(φ−φ̂)] per sample, flattened; inf if a load
    buckles the model."""
    try:
        pred = model.forward(loads[:, 0], loads[:, 1], loads[:, 2])
    except ValueError:
        return np.full(3 * len(loads), np.inf)
    scale = np.array([1.0 / model.length, 1.0 / model.length, 1.0]) * np.asarray(weights)
    return ((pred - poses) * scale).ravel()


def _force_misfit(model: PRB3R, loads, poses, floor: float) -> np.ndarray:
    """Relative error of the sensorless estimate on loaded samples: (F̂ − F)/max(F, floor),
    F̂ = force_from_angle(φ, mz, direction of the sample's force); 1 where it has no answer."""
    f = np.hypot(loads[:, 0], loads[:, 1])
    d = np.arctan2(loads[:, 1], loads[:, 0])
    est = model.force_from_angle(poses[:, 2], loads[:, 2], d, errors="nan")
    r = (est - f) / np.maximum(f, floor)
    return np.where(np.isfinite(r), r, 1.0)


def optimize(samples, length: float, ei: float, *, rigid_tip: float = 0.0, step: float = 0.05,
             gamma_bounds: tuple[float, float] = (0.05, 0.5), n_ratio_bins: int = 8,
             force_tol: float | None = None, refine: bool = True, top: int = 4, screen: int = 40,
             weights: tuple[float, float, float] = (1.0, 1.0, 1.0), objective: str = "pose") -> PRB3R:
    """PRB 3R parameter search of §3.4 on ``samples`` (N, 6): rows (fx, fy, mz, x, y, φ)
    with tip loads (N, N, N·m) and the measured tip pose (m, m, rad) they produced.

    Stage 1 (the thesis' search): link factors γ0..γ3 run over a grid (``step``) on
    ``gamma_bounds`` summing to 1. For each set, joint angles come from inverse kinematics
    of each pose and joint torques from eq 3.3; k_init is the least-squares stiffness of the
    pure-moment rows (|F| ≤ ``force_tol``, default 1e-6·EI/L²) and k_fin that of the loaded
    rows; sets are ranked by ‖k_init − k_fin‖ (normalised by EI/L), and a set's stiffness is
    the mean of per-bin least-squares values over load-ratio bins κ = Mz²/(2·|F|·EI)
    (eq 3.8), so every load mode weighs the same. If the samples lack either kind of row the
    sets are ranked by tip-pose error instead.

    Stage 2 (``refine``, default on): the inverse-kinematics stiffness estimates are biased
    wherever a 3R chain cannot follow the beam exactly, so link sets are also screened by the
    pose misfit [(x−x̂)/L, (y−ŷ)/L, φ−φ̂] of their least-squares stiffness (the ``screen`` sets
    whose joint torques are closest to constant springs, to bound the cost); the thesis pick
    and the ``top`` best-screened sets get their k_θ polished by least squares on that
    misfit, and the set with the least misfit wins. ``weights`` (w_x, w_y, w_φ) weigh the
    misfit terms. When the samples hold pure-moment rows, the polish keeps the total
    compliance Σ1/k_θ they measure, so the model bends the unloaded tip to the measured
    free-space angles. ``objective="force"`` replaces the pose misfit by the relative error
    of ``force_from_angle`` on the loaded rows, for a model meant for sensorless force
    estimation. With ``refine=False`` the result is the
    pure thesis pick. ``model.report`` (OptimizeReport) records both.
    """
    length = positive("length", length)
    ei = positive("ei", ei)
    rigid_tip = non_negative("rigid_tip", rigid_tip)
    s = finite_array("samples", samples, (6,))
    if s.ndim != 2 or s.shape[0] < 3:
        raise ValueError(f"samples must be an (N, 6) array with N >= 3, got shape {s.shape}")
    lo, hi = gamma_bounds
    if not (0 <= lo < hi <= 1):
        raise ValueError(f"gamma_bounds must satisfy 0 <= lo < hi <= 1, got {gamma_bounds!r}")
    if n_ratio_bins < 1:
        raise ValueError(f"n_ratio_bins must be >= 1, got {n_ratio_bins!r}")
    if not (isinstance(top, int) and top >= 1):
        raise ValueError(f"top must be an int >= 1, got {top!r}")
    if not (isinstance(screen, int) and screen >= 1):
        raise ValueError(f"screen must be an int >= 1, got {screen!r}")
    f_scale = ei / length ** 2
    ftol = 1e-6 * f_scale if force_tol is None else non_negative("force_tol", force_tol)
    loads, poses = s[:, :3], s[:, 3:]
    fmag = np.hypot(loads[:, 0], loads[:, 1])
    pure = fmag <= ftol
    loaded = ~pure
    grid = _gamma_grid(step, lo, hi)
    # of the two elbow solutions keep, per sample, the one whose springs all carry their
    # torque the right way (τ_i·Θ_i > 0, eq 3.4 with k_i > 0); ties go to the smaller Σ Θ²
    th_a, th_b, reach = inverse_kinematics(grid[:, None, :], length, poses[None, :, :], rigid_tip, both=True)
    tau_a = _sample_torques(grid, length, th_a, loads, rigid_tip)
    tau_b = _sample_torques(grid, length, th_b, loads, rigid_tip)
    good_a = (tau_a * th_a > 0).sum(-1) - 1e-3 * (th_a ** 2).sum(-1)
    good_b = (tau_b * th_b > 0).sum(-1) - 1e-3 * (th_b ** 2).sum(-1)
    use_b = (good_b > good_a)[..., None]
    theta = np.where(use_b, th_b, th_a)
    tau = np.where(use_b, tau_b, tau_a)
    unit = ei / length
    reach_ok = reach.max(axis=1) <= 1e-3 * length
    use_consistency = pure.sum() >= 1 and loaded.sum() >= 1

    def stage1_stiffness(gi):
        try:
            return _ratio_averaged_stiffness(tau[gi], theta[gi], loads, pure, ei, unit, n_ratio_bins)
        except ValueError:
            return None, []

    w = vector("weights", weights, 3)
    if np.any(w < 0) or not np.any(w > 0):
        raise ValueError(f"weights must be >= 0 and not all zero, got {w.tolist()}")

    if objective == "pose":
        def misfit(model):
            return _pose_misfit(model, loads, poses, w)
    elif objective == "force":
        if loaded.sum() == 0:
            raise ValueError("objective: 'force' needs samples with a tip force")
        f_floor = 1e-3 * f_scale

        def misfit(model):
            return _force_misfit(model, loads[loaded], poses[loaded], f_floor)
    else:
        raise ValueError(f"objective must be 'pose' or 'force', got {objective!r}")

    def misfit_rms(gamma, k):
        r = misfit(PRB3R(length, ei, gamma, k, rigid_tip))
        return float(np.sqrt(np.mean(r ** 2)))

    k_init = k_fin = None
    if use_consistency:
        k_init = _lsq_stiffness(tau, theta, pure) / unit
        k_fin = _lsq_stiffness(tau, theta, loaded) / unit
        score = np.linalg.norm(k_init - k_fin, axis=1)
        valid = np.all(k_init > 0, axis=1) & np.all(k_fin > 0, axis=1) & reach_ok
        criterion = "k_consistency"
    else:
        k_all = _lsq_stiffness(tau, theta, np.ones(len(s), dtype=bool)) / unit
        valid = np.all(k_all > 0, axis=1) & reach_ok
        score = np.full(len(grid), np.inf)
        for gi in np.flatnonzero(valid):
            score[gi] = misfit_rms(grid[gi], k_all[gi])
        criterion = "tip_error"
    score = np.where(valid & np.isfinite(score), score, np.inf)
    if not np.isfinite(score).any():
        raise ValueError("samples: no link set explains the poses (unreachable or non-positive stiffness)")
    ranked = [int(i) for i in np.argsort(score) if np.isfinite(score[i])]
    thesis_pick = ranked[0]
    gi_best, k_best, bins = thesis_pick, *stage1_stiffness(thesis_pick)
    if k_best is None:
        raise ValueError("samples: no positive joint stiffness fits the chosen link set")
    if refine:
        k_all = _lsq_stiffness(tau, theta, np.ones(len(s), dtype=bool)) / unit
        # cheap pre-screen over the whole grid: how far the joint torques are from constant
        # springs (relative τ − kΘ residual); only the best ``screen`` sets get forward solves
        resid = np.sum((tau - k_all[:, None, :] * unit * theta) ** 2, axis=(1, 2))
        resid = resid / np.maximum(np.sum(tau ** 2, axis=(1, 2)), 1e-300)
        ok = reach_ok & np.all(k_all > 0, axis=1) & np.isfinite(resid)
        order = [int(i) for i in np.argsort(np.where(ok, resid, np.inf))[:screen] if ok[i]]
        screen_rms = np.full(len(grid), np.inf)
        for gi in order:
            screen_rms[gi] = misfit_rms(grid[gi], k_all[gi])
        screen = screen_rms
        # total compliance Σ1/k_θ seen by the pure-moment rows: mz·L/EI·Σ1/k_θ = φ
        compliance = None
        if pure.any():
            m_n = loads[pure, 2] * length / ei
            if np.sum(m_n ** 2) > 0:
                compliance = float(np.sum(m_n * poses[pure, 2]) / np.sum(m_n ** 2))
                compliance = compliance if compliance > 0 else None
        finalists = [thesis_pick] + [int(i) for i in np.argsort(screen)[:top] if np.isfinite(screen[i])]
        best_rms = math.inf
        for gi in dict.fromkeys(finalists):
            start_k = k_best if gi == thesis_pick else k_all[gi]
            k = _refine_stiffness(length, ei, grid[gi], start_k, rigid_tip, misfit, compliance)
            rms = misfit_rms(grid[gi], k)
            if rms < best_rms:
                gi_best, best_rms = gi, rms
                k_best = k
                if gi != thesis_pick:
                    bins = []
        criterion += "+refined"
    gamma = grid[gi_best]
    model = PRB3R(length, ei, gamma, k_best, rigid_tip)
    pred = model.forward(loads[:, 0], loads[:, 1], loads[:, 2])
    tip_rmse = float(np.sqrt(np.mean(np.sum((pred[:, :2] - poses[:, :2]) ** 2, axis=1))))
    ang_rmse = float(np.sqrt(np.mean((pred[:, 2] - poses[:, 2]) ** 2)))
    model.report = OptimizeReport(
        gamma=tuple(float(v) for v in gamma), k_theta=tuple(float(v) for v in k_best),
        k_init=tuple(float(v) for v in k_init[gi_best]) if k_init is not None else None,
        k_fin=tuple(float(v) for v in k_fin[gi_best]) if k_fin is not None else None,
        criterion=criterion, score=float(score[gi_best]), tip_rmse=tip_rmse, angle_rmse=ang_rmse,
        n_samples=len(s), n_candidates=len(grid), load_ratio_bins=bins,
        thesis_gamma=tuple(float(v) for v in grid[thesis_pick]))
    return model


def _refine_stiffness(length, ei, gamma, k0, rigid_tip, misfit, compliance=None) -> np.ndarray:
    """k_θ minimising ``misfit(model)`` for a fixed link set (log-parametrised: stays > 0).

    With ``compliance`` c (from the pure-moment rows) the search keeps Σ 1/k_θ = c: a tip
    moment alone bends the PRB to mz·Σ1/k_i, so the free-space angles stay as the unloaded
    samples measured them and only the split of the compliance among the joints moves."""
    def stiffness(u):
        k = np.exp(np.append(u, 0.0))
        if compliance is not None:
            k = k * np.sum(1.0 / k) / compliance
        return k

    def res(u):
        return np.nan_to_num(misfit(PRB3R(length, ei, gamma, stiffness(u), rigid_tip)), posinf=10.0)
    k0 = np.asarray(k0, dtype=float)
    if compliance is not None:
        k0 = k0 * np.sum(1.0 / k0) / compliance
    start = np.log(k0[:2] / k0[2])
    if compliance is None:
        start = np.log(k0)
        stiffness = np.exp                                                    # noqa: F811
    sol = _sciopt.least_squares(res, start, method="lm", xtol=1e-10, ftol=1e-10)
    if sol.success and np.all(np.isfinite(sol.x)) and np.sum(res(sol.x) ** 2) <= np.sum(res(start) ** 2):
        return stiffness(sol.x)
    return k0


def _ratio_averaged_stiffness(tau, theta, loads, pure, ei, unit, n_bins):
    """Normalised k_θ for one link set: mean over load-ratio bins of the per-bin
    least-squares stiffness (loaded rows); pure-moment rows only if nothing else exists."""
    loaded = ~pure
    if loaded.sum() < 2 * n_bins:
        n_bins = max(1, int(loaded.sum() // 2))
    if loaded.sum() == 0:
        k = _lsq_stiffness(tau[None], theta[None], pure)[0] / unit
        return k, []
    fmag = np.hypot(loads[:, 0], loads[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = loads[:, 2] ** 2 / (2.0 * fmag * ei)          # eq 3.8 (dimensionless)
    r = ratio[loaded]
    edges = np.unique(np.quantile(r, np.linspace(0.0, 1.0, n_bins + 1)))
    ks, bins = [], []
    idx = np.flatnonzero(loaded)
    which = np.clip(np.searchsorted(edges, r, side="right") - 1, 0, max(len(edges) - 2, 0))
    for b in range(max(len(edges) - 1, 1)):
        rows = np.zeros(len(loads), dtype=bool)
        rows[idx[which == b]] = True
        if rows.sum() == 0:
            continue
        k = _lsq_stiffness(tau[None], theta[None], rows)[0] / unit
        if np.all(np.isfinite(k)) and np.all(k > 0):
            ks.append(k)
            bins.append({"ratio_lo": float(edges[b]), "ratio_hi": float(edges[min(b + 1, len(edges) - 1)]),
                         "n": int(rows.sum()), "k_theta": [float(v) for v in k]})
    if not ks:
        k = _lsq_stiffness(tau[None], theta[None], np.ones(len(loads), dtype=bool))[0] / unit
        if not (np.all(np.isfinite(k)) and np.all(k > 0)):
            raise ValueError("samples: no positive joint stiffness fits the chosen link set")
        return k, []
    return np.mean(ks, axis=0), bins
