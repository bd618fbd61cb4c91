"""Fitting the slave's catheter model from bench measurements (thesis §3.4, §6.3).

Pure functions of measured data, used by the bench calibration procedure
(``sim.scenarios.calibration`` runs the experiments on the simulated bench):

* ``fit_handle_map`` — push/pull branches of the eq 3.12 handle map;
* ``play_angles`` — the hysteresis map followed as a play operator along a handle record;
* ``fit_wall_friction`` — the Coulomb friction coefficient of the tip on the tissue, from the
  spread of the measured force directions about the wall normal;
* ``fit_free_tip_curve`` — where the free tip sits along the contact direction for a tip
  angle (push branch), for the position channel of contact detection;
* ``fit_prb`` — PRB 3R parameters *and* the flexural rigidity EI from contact rows
  (fx, fy, φ_free, x, y, φ): ``prb3r.optimize`` per candidate EI, with the actuation moment of
  a uniform section mz = EI·φ_free/L (eq 2.20); the winner has the smallest force-estimation
  error on the loaded rows.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.calibration import Geometry
from shared.models import prb3r
from shared.models.maps import HandleAngleMap, HysteresisMap


def fit_handle_map(handle: np.ndarray, angle: np.ndarray, direction: np.ndarray,
                   d0_grid: tuple[float, ...] = (0.5e-3, 1e-3, 1.5e-3, 2e-3, 3e-3, 4e-3, 5e-3)) -> HysteresisMap:
    """Hysteresis map from settled samples: handle (m), tip angle (rad), direction ±1.

    Each branch gets its own offset d0 of the eq 3.12 form (chosen on ``d0_grid`` by the fit's
    RMSE): the pull branch is roughly the push branch shifted by the play, which a shared
    d0 = 1 mm cannot follow."""
    d = np.asarray(handle, float)
    a = np.asarray(angle, float)
    push = np.asarray(direction) > 0

    def best(mask: np.ndarray) -> HandleAngleMap:
        fits = []
        for d0 in d0_grid:
            try:
                fits.append(HandleAngleMap.fit(d[mask], a[mask], d0))
            except ValueError:
                continue
        if not fits:
            raise ValueError("handle map: no eq 3.12 fit for a branch")
        return min(fits, key=lambda m: m.report.rmse if m.report else math.inf)

    return HysteresisMap(push=best(push), pull=best(~push))


def play_angles(hmap: HysteresisMap, d_eff: np.ndarray, phi0: float) -> np.ndarray:
    """Free-space angles (rad) along an effective-handle record (m) from angle phi0 (rad)."""
    out = np.empty_like(d_eff)
    lo, hi = hmap.handle_range
    phi = phi0
    for i, d in enumerate(np.clip(d_eff, lo, hi)):
        phi = float(hmap.step(d, phi))
        out[i] = phi
    return out



def fit_wall_friction(rows: np.ndarray, normal: float, min_force: float = 5 * 9.80665e-3) -> float:
    """Coulomb coefficient μ of the tip on the wall from contact rows (fx, fy, ...) in N.

    While the tip slides along the wall the force on it leans by atan μ from the normal
    ``normal`` (rad), to one side or the other with the sliding direction; rows taken while
    it sticks lie inside that cone. μ is the tangent of the median lean of the rows above
    ``min_force`` (N): most settled rows of a push-then-release record lie on the cone's edges."""
    rows = np.asarray(rows, float)
    f = np.hypot(rows[:, 0], rows[:, 1])
    lean = np.angle(np.exp(1j * (np.arctan2(rows[:, 1], rows[:, 0]) - normal)))
    lean = np.abs(lean[f > min_force])
    if len(lean) < 4:
        raise ValueError("rows: need at least 4 rows above min_force to fit the wall friction")
    return float(math.tan(float(np.median(lean))))


def fit_free_tip_curve(rows: np.ndarray, direction: float, degree: int = 3) -> tuple[float, ...]:
    """Free-space tip position along ``direction`` (rad) against the tip angle, from settled
    free-space rows (…, φ, x, y, φ) of one branch (m, rad): polynomial coefficients of
    ``degree``, highest power first (``numpy.polyval``)."""
    rows = np.asarray(rows, float)
    if len(rows) < degree + 2:
        raise ValueError(f"rows: need at least {degree + 2} free-space rows for the tip curve")
    p = rows[:, 3] * math.cos(direction) + rows[:, 4] * math.sin(direction)
    return tuple(float(c) for c in np.polyfit(rows[:, 5], p, degree))


def _directions(rows: np.ndarray, direction: float | None) -> np.ndarray:
    return np.arctan2(rows[:, 1], rows[:, 0]) if direction is None else np.full(len(rows), float(direction))


def _force_rmse(model: prb3r.PRB3R, rows: np.ndarray, direction: float | None = None) -> tuple[float, int]:
    """RMSE (N) of the sensorless force over loaded rows, and the count of unexplained rows."""
    f_true = np.hypot(rows[:, 0], rows[:, 1])
    direction = _directions(rows, direction)
    f_est = model.force_from_angle(rows[:, 5], model.actuation_moment(rows[:, 2]), direction, errors="nan")
    err = f_est - f_true
    ok = np.isfinite(err)
    rmse = float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else math.inf
    return rmse, int((~ok).sum())


def fit_prb(rows: np.ndarray, geometry: Geometry, ei: float = 1.0e-3, direction: float | None = None,
            extra_gammas: tuple[tuple[float, float, float, float], ...] = (
                prb3r.SU_GAMMA, (0.05, 0.4, 0.5, 0.05))) -> tuple[prb3r.PRB3R, float, dict[str, Any]]:
    """PRB 3R from bench rows (fx, fy, φ_free, x, y, φ) — loaded rows and free rows (f = 0).

    1. §3.4: ``prb3r.optimize`` on the rows, the actuation moment of a uniform section
       standing in for the pull wire, mz = EI·φ_free/L (eq 2.20);
    2. its link factors (and ``extra_gammas``: Su's and the thesis' ch. 6 set) are kept and
       the spring stiffnesses refined by least squares on what the slave uses the model for —
       the sensorless force of ``force_from_angle`` against the measured force on the loaded
       rows. A pull wire bends the section unevenly, which a pure tip moment cannot mimic, so
       the §3.4 consistency criterion alone can leave degenerate springs.

    ``direction`` (rad): the force direction the slave will assume (the wall normal); None
    uses each row's measured direction. Fitting with the slave's assumption lets the model
    absorb the average effect of tangential (friction) forces it cannot see.
    ``ei`` only sets the scale of the normalised stiffnesses (k_i = k_θi·EI/L). Returns the
    model, EI and a report with the force RMSE (gf) of both steps."""
    from scipy import optimize as sciopt

    L, lt = geometry.flex_length, geometry.tip_length
    fmag = np.hypot(rows[:, 0], rows[:, 1])
    loaded = rows[fmag > 2 * 9.80665e-3]
    if len(loaded) < 4:
        raise ValueError("rows: need at least 4 loaded rows (|F| > 2 gf) to fit the PRB model")
    mz = ei * rows[:, 2] / L  # eq 2.20 for a uniform section: φ_free = mz·L/EI
    samples = np.column_stack([rows[:, 0], rows[:, 1], mz, rows[:, 3], rows[:, 4], rows[:, 5]])
    report: dict[str, Any] = {}
    gammas = []
    try:
        first = prb3r.optimize(samples, L, ei, rigid_tip=lt)
        report["optimize_gamma"] = list(first.gamma)
        report["optimize_k_theta"] = list(first.k_theta)
        report["optimize_force_rmse_gf"] = _force_rmse(first, loaded, direction)[0] / 9.80665e-3
        gammas.append(first.gamma)
    except ValueError as exc:
        report["optimize_error"] = str(exc)
    gammas.extend(g for g in extra_gammas if g not in gammas)

    def residual(logk: np.ndarray, gamma) -> np.ndarray:
        m = prb3r.PRB3R(L, ei, gamma, np.exp(logk), rigid_tip=lt)
        f_true = np.hypot(loaded[:, 0], loaded[:, 1])
        f_est = m.force_from_angle(loaded[:, 5], m.actuation_moment(loaded[:, 2]), dirs, errors="nan")
        r = (f_est - f_true) / 9.80665e-3
        return np.where(np.isfinite(r), r, 50.0)

    dirs = _directions(loaded, direction)
    best = None
    for gamma in gammas:
        for k0 in ((3.0, 3.0, 3.0), (1.0, 3.0, 10.0), (10.0, 3.0, 1.0)):
            try:
                sol = sciopt.least_squares(residual, np.log(k0), args=(gamma,), bounds=(np.log(0.05), np.log(500.0)))
            except ValueError:
                continue
            if best is None or sol.cost < best[0]:
                best = (sol.cost, gamma, np.exp(sol.x))
    if best is None:
        raise ValueError("rows: no PRB parameters explain the loaded rows")
    _, gamma, k = best
    model = prb3r.PRB3R(L, ei, gamma, k, rigid_tip=lt)
    rmse, bad = _force_rmse(model, loaded, direction)
    report.update({"prb_force_rmse_gf": rmse / 9.80665e-3, "prb_unexplained_rows": bad, "ei": ei,
                   "gamma": list(model.gamma), "k_theta": list(model.k_theta), "rows": int(len(rows)),
                   "loaded_rows": int(len(loaded))})
    return model, ei, report
