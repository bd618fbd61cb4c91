"""Scenario metrics (DESIGN.md keys), pure functions of recorded arrays.

Forces in the outputs are gram-force (``_gf``), times in s, FTI in gf·s. "Once in contact"
means from the first recorded contact (true force above ``CONTACT_GF``) onward.
"""
from __future__ import annotations

import math

import numpy as np

from shared.units import GF

CONTACT_GF = 0.5
"""True force above which the tip counts as touching, gf."""
BAND_GF = (10.0, 40.0)
"""Clinical working band for in_band_frac, gf."""

KEYS = ("fti_gfs", "fti_fixed_handle_gfs", "fti_ratio", "in_band_frac", "rms_error_gf", "steady_state_error_gf",
        "max_force_gf", "contact_loss_frac", "freq_est_hz", "resync_cycles", "force_est_rmse_gf")


def empty() -> dict[str, float | None]:
    """Every DESIGN.md metric key, not applicable (None) until set."""
    return {k: None for k in KEYS}


def fti(t: np.ndarray, force_n: np.ndarray) -> float:
    """Force-time integral, gf·s (trapezoid)."""
    if len(t) < 2:
        return 0.0
    return float(np.trapezoid(force_n / GF, t)) if hasattr(np, "trapezoid") else float(np.trapz(force_n / GF, t))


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
    m = after_first_contact(force_n)
    if not m.any():
        return 0.0
    f = force_n[m] / GF
    return float(np.mean((f >= BAND_GF[0]) & (f <= BAND_GF[1])))


def contact_loss_frac(force_n: np.ndarray) -> float:
    m = after_first_contact(force_n)
    if not m.any():
        return 1.0
    return float(np.mean(force_n[m] <= CONTACT_GF * GF))


def rms_error_gf(force_n: np.ndarray, setpoint_n: float) -> float:
    return float(np.sqrt(np.mean((force_n - setpoint_n) ** 2)) / GF) if len(force_n) else math.nan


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


def estimate_rmse_gf(t: np.ndarray, force_n: np.ndarray, est_n: np.ndarray, est_stamp: np.ndarray) -> float:
    """RMS of (estimate − truth at the estimate's frame time), gf, over samples with an estimate."""
    ok = np.isfinite(est_n) & np.isfinite(est_stamp)
    if not ok.any():
        return math.nan
    truth_then = np.interp(est_stamp[ok], t, force_n)
    return float(np.sqrt(np.mean((est_n[ok] - truth_then) ** 2)) / GF)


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
