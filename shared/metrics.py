"""Scenario metrics (the metric keys of docs/commands.md), pure functions of recorded arrays.

One implementation for the closed-loop scenarios (``sim.scenarios``, simulator truth) and
the session reports (``master.report``, the bench's force sensor in an MCAP log, as
``catheter-sim demo`` prints them). Inputs are SI (s, N); forces in the outputs are
gram-force (``_gf``), FTI in gf·s. "Once in contact" means from the first sample whose force
exceeds ``CONTACT_GF`` onward.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from shared.bands import BANDS, force_band
from shared.units import GF

CONTACT_GF = 0.5
"""Force above which the tip counts as touching, gf."""
BAND_GF = (10.0, 40.0)
"""Clinical working band for in_band_frac, gf."""

KEYS = ("fti_gfs", "fti_fixed_handle_gfs", "fti_ratio", "in_band_frac", "rms_error_gf", "steady_state_error_gf",
        "max_force_gf", "contact_loss_frac", "freq_est_hz", "resync_cycles", "force_est_rmse_gf",
        "force_est_valid_frac", "fti_ratio_equal_mean")


def empty() -> dict[str, float | None]:
    """Every metric key of docs/commands.md, not applicable (None) until set."""
    return {k: None for k in KEYS}


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.trapezoid(y, t)) if hasattr(np, "trapezoid") else float(np.trapz(y, t))


def fti(t: np.ndarray, force_n: np.ndarray) -> float:
    """Force-time integral, gf·s (trapezoid; non-finite samples skipped)."""
    t, force_n = np.asarray(t, float), np.asarray(force_n, float)
    ok = np.isfinite(force_n)
    if ok.sum() < 2:
        return 0.0
    return _trapezoid(force_n[ok] / GF, t[ok])


def after_first_contact(force_n: np.ndarray) -> np.ndarray:
    """Mask: samples from the first contact onward."""
    touching = force_n > CONTACT_GF * GF
    if not touching.any():
        return np.zeros_like(touching)
    first = int(np.argmax(touching))
    m = np.zeros_like(touching)
    m[first:] = True
    return m


def in_band_frac(force_n: np.ndarray) -> float:
    """Share of the samples from the first contact on within ``BAND_GF``."""
    m = after_first_contact(force_n)
    if not m.any():
        return 0.0
    f = force_n[m] / GF
    return float(np.mean((f >= BAND_GF[0]) & (f <= BAND_GF[1])))


def contact_loss_frac(force_n: np.ndarray) -> float:
    """Share of the samples from the first contact on with the tip off the tissue."""
    m = after_first_contact(force_n)
    if not m.any():
        return 1.0
    return float(np.mean(force_n[m] <= CONTACT_GF * GF))


def rms_error_gf(force_n: np.ndarray, setpoint_n: float) -> float:
    return float(np.sqrt(np.mean((force_n - setpoint_n) ** 2)) / GF) if len(force_n) else math.nan


def steady_state_error_gf(force_n: np.ndarray, setpoint_n: float) -> float:
    """|mean force − setpoint|, gf."""
    return abs(float(np.mean(force_n)) - setpoint_n) / GF if len(force_n) else math.nan


def settling(t: np.ndarray, force_n: np.ndarray, setpoint_n: float, tol_n: float) -> float:
    """Time (s) from the first contact until the force stays within ±tol of the setpoint."""
    m = after_first_contact(force_n)
    if not m.any():
        return math.nan
    t0 = float(t[m][0])
    outside = np.abs(force_n - setpoint_n) > tol_n
    outside &= m
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    if last == len(t) - 1:
        return math.inf
    return float(t[last + 1] - t0)


def overshoot_gf(force_n: np.ndarray, setpoint_n: float) -> float:
    return float(max(0.0, (np.max(force_n) - setpoint_n) / GF)) if len(force_n) else math.nan


def estimate_rmse_gf(t: np.ndarray, force_n: np.ndarray, est_n: np.ndarray, est_stamp: np.ndarray,
                     contact_only: bool = False) -> float:
    """RMS of (estimate − truth at the estimate's frame time), gf, over samples with an estimate
    (``contact_only``: and a true force above ``CONTACT_GF`` then).

    ``t``/``force_n``: the reference force record; ``est_stamp``: the time (same clock) of the
    camera frame each estimate was made from — comparing with the force at the publishing time
    instead would count the camera's latency on moving tissue as estimation error."""
    ok = np.isfinite(est_n) & np.isfinite(est_stamp)
    truth_then = np.interp(est_stamp[ok], t, force_n)
    err = est_n[ok] - truth_then
    if contact_only:
        err = err[truth_then > CONTACT_GF * GF]
    if not err.size:
        return math.nan
    return float(np.sqrt(np.mean(err ** 2)) / GF)


def force_range_match(t: np.ndarray, force_n: np.ndarray, est_n: np.ndarray,
                      est_stamp: np.ndarray) -> dict[str, float | None]:
    """Per force range (``shared.bands``: insufficient / safe / excessive), the share of the
    contact samples whose true force lies in it that the estimate puts in it too: the truth
    taken at the estimate's frame time (as ``estimate_rmse_gf``), contact meaning a true force
    above ``CONTACT_GF``; a sample without a valid estimate counts as a miss. None for a
    range the record never reached."""
    est_n, est_stamp = np.asarray(est_n, float), np.asarray(est_stamp, float)
    have = np.isfinite(est_stamp)
    truth = np.interp(est_stamp[have], t, force_n)
    est = est_n[have]
    touch = truth > CONTACT_GF * GF
    true_band = np.array([force_band(f) for f in truth[touch]])
    est_band = np.array([force_band(e) if math.isfinite(e) else "" for e in est[touch]])
    return {b: (float(np.mean(est_band[true_band == b] == b)) if np.any(true_band == b) else None) for b in BANDS}


def estimate_valid_frac(est_n: np.ndarray) -> float:
    """Share of the samples that carry a valid estimate (finite; NaN marks one flagged invalid
    or missing): the estimates ``estimate_rmse_gf`` leaves out are counted here, not dropped."""
    est_n = np.asarray(est_n, float)
    return float(np.mean(np.isfinite(est_n))) if est_n.size else math.nan


def late_mean(values: np.ndarray, share: float = 0.25) -> float | None:
    """Mean of the finite values in the last ``share`` of a record (a settled estimate), or None."""
    values = np.asarray(values, float)
    tail = values[-max(1, int(len(values) * share)):] if len(values) else values
    tail = tail[np.isfinite(tail)]
    return float(np.mean(tail)) if tail.size else None


def force_control_metrics(t: np.ndarray, force_n: np.ndarray, setpoint_n: float,
                          est_n: np.ndarray | None = None, est_stamp: np.ndarray | None = None,
                          freq_hz: np.ndarray | None = None, reference: tuple[np.ndarray, np.ndarray] | None = None
                          ) -> dict[str, float | None]:
    """The force-holding metrics of one evaluation window (force control on, settled).

    ``t``/``force_n``: time (s) and true contact force (N) over the window; ``est_n``/``est_stamp``:
    the sensorless estimate and its frame time; ``freq_hz``: the tissue-frequency estimate;
    ``reference``: (t, force) record to read the truth at the frame times from (default the
    window itself). Returns ``fti_gfs``, ``in_band_frac``, ``contact_loss_frac``,
    ``rms_error_gf``, ``steady_state_error_gf``, ``mean_force_gf``, ``max_force_gf``,
    ``force_est_rmse_gf``, ``force_est_valid_frac``, ``freq_est_hz`` (None where not applicable)."""
    t, force_n = np.asarray(t, float), np.asarray(force_n, float)
    out: dict[str, float | None] = {
        "fti_gfs": fti(t, force_n), "in_band_frac": in_band_frac(force_n),
        "contact_loss_frac": contact_loss_frac(force_n), "rms_error_gf": rms_error_gf(force_n, setpoint_n),
        "steady_state_error_gf": steady_state_error_gf(force_n, setpoint_n),
        "mean_force_gf": float(np.mean(force_n)) / GF if len(force_n) else None,
        "max_force_gf": float(np.max(force_n)) / GF if len(force_n) else None,
        "force_est_rmse_gf": None, "force_est_valid_frac": None, "freq_est_hz": None}
    if est_n is not None and est_stamp is not None:
        rt, rf = reference if reference is not None else (t, force_n)
        out["force_est_rmse_gf"] = estimate_rmse_gf(np.asarray(rt, float), np.asarray(rf, float),
                                                    np.asarray(est_n, float), np.asarray(est_stamp, float))
        out["force_est_valid_frac"] = estimate_valid_frac(est_n)
    if freq_hz is not None:
        out["freq_est_hz"] = late_mean(freq_hz)
    return out


def fti_ratio(fti_gfs: float | None, fti_fixed_handle_gfs: float | None) -> float | None:
    """FTI with force control over the FTI with the handle held fixed (Table 6.2's ratio; with
    the baseline whose fixed handle gives the same mean force, ``fti_ratio_equal_mean``)."""
    if fti_gfs is None or not fti_fixed_handle_gfs or fti_fixed_handle_gfs <= 0:
        return None
    return fti_gfs / fti_fixed_handle_gfs


def resync_cycles(t: np.ndarray, freq_est: np.ndarray, t_step: float, f1: float, tol: float = 0.03) -> float:
    """Tissue cycles (at f1) after ``t_step`` until the frequency estimate enters ±tol·f1 for good."""
    after = t >= t_step
    if not after.any():
        return math.nan
    bad = after & ~(np.abs(freq_est - f1) <= tol * f1)
    if not bad.any():
        return 0.0
    last = int(np.flatnonzero(bad)[-1])
    if last == len(t) - 1:
        return math.inf
    return float((t[last + 1] - t_step) * f1)


def finite_or_none(v: float | None) -> float | None:
    """JSON-safe: NaN/inf become None."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def clean(out: Mapping) -> dict:
    """A metrics dict with every float JSON-safe."""
    return {k: (finite_or_none(v) if isinstance(v, float) else v) for k, v in out.items()}
