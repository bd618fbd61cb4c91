"""Session report from an MCAP log: PNG plots (force with bands, FTI, tip angle, handle,
tissue-frequency estimate) and a JSON summary with the scenario metrics of DESIGN.md.

Phases come from the log's ``session`` metadata (``phases``: JSON list of {"label", "t"}, s
from the session start, as written by ``catheter-master console --script``); the metrics use
the ``compensation`` window (motion compensation on, after a settling time) and the
``fixed`` window (handle held fixed on the same beating tissue) for the FTI ratio.
Force is the bench sensor's (``force_measured``) when present, else the estimate; gf.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from master.feedback import EXCESSIVE_GF, INSUFFICIENT_GF
from master.session_log import read_session
from shared.units import GF

CLINICAL_LOW_GF, CLINICAL_HIGH_GF = 10.0, 40.0
CONTACT_GF = 1.0
SETTLE_S = 2.0
"""Start of a window ignored by the metrics (transient after a mode change), s."""


def session_metadata(path: str | Path) -> dict:
    with open(path, "rb") as f:
        for md in make_reader(f).iter_metadata():
            if md.name == "session":
                return dict(md.metadata)
    return {}


def measured_series(msgs: list[dict]) -> dict[str, np.ndarray]:
    """Columns of ``slave/measured`` (time from the first message, s; SI values; NaN where null)."""
    def col(key, f=lambda v: v):
        return np.array([np.nan if m.get(key) is None else f(m[key]) for m in msgs], dtype=float)
    t = np.array([m["stamp"] for m in msgs], dtype=float)
    return {
        "t": t, "seq": np.array([m["seq"] for m in msgs], dtype=float),
        "force_measured": col("force_measured"), "force_estimate": col("force_estimate"),
        "handle": col("handle"), "handle_setpoint": col("handle_setpoint"),
        "tip_angle": np.array([np.nan if not m.get("tip") else m["tip"][2] for m in msgs], dtype=float),
        "tissue_frequency": col("tissue_frequency"),
        "contact": np.array([bool(m.get("contact")) for m in msgs], dtype=float),
    }


def _integrate(t: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(y)
    if ok.sum() < 2:
        return 0.0
    return float(np.trapezoid(y[ok], t[ok]) if hasattr(np, "trapezoid") else np.trapz(y[ok], t[ok]))


def _window(t: np.ndarray, phases: dict[str, float], start: str, end: str | None, settle: float) -> np.ndarray:
    if start not in phases:
        return np.zeros_like(t, dtype=bool)
    t1 = phases.get(end, math.inf) if end else math.inf
    return (t >= phases[start] + settle) & (t < t1)


def session_metrics(s: dict[str, np.ndarray], phases: dict[str, float], setpoint_gf: float) -> dict:
    """Scenario metrics (DESIGN.md keys) from measured columns; ``phases``: label → t (s, same origin as s["t"])."""
    t = s["t"]
    f_gf = np.where(np.isfinite(s["force_measured"]), s["force_measured"], s["force_estimate"]) / GF
    comp = _window(t, phases, "compensation", "fixed", SETTLE_S)
    fixed = _window(t, phases, "fixed", "release", SETTLE_S)
    out: dict = {k: None for k in ("fti_gfs", "fti_fixed_handle_gfs", "fti_ratio", "in_band_frac", "rms_error_gf",
                                   "steady_state_error_gf", "max_force_gf", "contact_loss_frac", "freq_est_hz",
                                   "resync_cycles", "force_est_rmse_gf")}
    fin = np.isfinite(f_gf)
    out["max_force_gf"] = float(np.nanmax(f_gf)) if fin.any() else None
    if comp.sum() >= 2:
        fc = f_gf[comp]
        dur_c = float(t[comp][-1] - t[comp][0])
        out["fti_gfs"] = _integrate(t[comp], np.where(fc > CONTACT_GF, fc, 0.0))
        ok = np.isfinite(fc)
        out["in_band_frac"] = float(np.mean((fc[ok] >= CLINICAL_LOW_GF) & (fc[ok] <= CLINICAL_HIGH_GF))) if ok.any() else None
        err = fc[ok] - setpoint_gf
        out["rms_error_gf"] = float(np.sqrt(np.mean(err ** 2))) if ok.any() else None
        out["steady_state_error_gf"] = float(abs(np.mean(err))) if ok.any() else None
        out["contact_loss_frac"] = float(np.mean(~(fc[ok] > CONTACT_GF))) if ok.any() else None
        fq = s["tissue_frequency"][comp]
        out["freq_est_hz"] = float(np.nanmedian(fq)) if np.isfinite(fq).any() else None
        if fixed.sum() >= 2:
            ff = f_gf[fixed]
            dur_f = float(t[fixed][-1] - t[fixed][0])
            fti_f = _integrate(t[fixed], np.where(ff > CONTACT_GF, ff, 0.0))
            # the fixed-handle window may be shorter: compare at equal duration
            out["fti_fixed_handle_gfs"] = fti_f * (dur_c / dur_f) if dur_f > 0 else None
            if out["fti_fixed_handle_gfs"]:
                out["fti_ratio"] = out["fti_gfs"] / out["fti_fixed_handle_gfs"]
    both = np.isfinite(s["force_measured"]) & np.isfinite(s["force_estimate"]) & (s["force_measured"] / GF > CONTACT_GF)
    if both.sum() > 0:
        d = (s["force_estimate"][both] - s["force_measured"][both]) / GF
        out["force_est_rmse_gf"] = float(np.sqrt(np.mean(d ** 2)))
    return out


def sequence_check(msgs: list[dict]) -> dict:
    """Gaps and reorderings in a channel's wire sequence numbers."""
    seq = np.array([m["seq"] for m in msgs], dtype=np.int64)
    if seq.size < 2:
        return {"messages": int(seq.size), "missing": 0, "out_of_order": 0}
    d = np.diff(seq)
    return {"messages": int(seq.size), "missing": int(np.sum(d[d > 1] - 1)), "out_of_order": int(np.sum(d <= 0))}


def write_report(path: str | Path, out_dir: str | Path) -> dict:
    """Plots + ``summary.json`` in ``out_dir``; returns the summary."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path, out = Path(path), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    msgs = read_session(path)
    measured = msgs.get("slave/measured", [])
    if len(measured) < 2:
        raise ValueError(f"path: {path} holds fewer than 2 slave/measured messages")
    meta = session_metadata(path)
    s = measured_series(measured)
    t_start = float(meta["t_start"]) if "t_start" in meta else float(s["t"][0])
    s["t"] = s["t"] - t_start
    phases = {p["label"]: float(p["t"]) for p in json.loads(meta.get("phases", "[]"))}
    setpoint_gf = float(meta.get("setpoint_gf", 20.0))
    metrics = session_metrics(s, phases, setpoint_gf)
    t = s["t"]
    fm, fe = s["force_measured"] / GF, s["force_estimate"] / GF
    plots = []

    def save(fig, name):
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=90)
        plt.close(fig)
        plots.append(p.name)

    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.axhspan(0, INSUFFICIENT_GF, color="gold", alpha=0.15, label="insufficient")
    ax.axhspan(INSUFFICIENT_GF, EXCESSIVE_GF, color="green", alpha=0.12, label="safe")
    ax.axhspan(EXCESSIVE_GF, max(60.0, np.nanmax(np.r_[fm, fe, 0]) * 1.1), color="red", alpha=0.1, label="excessive")
    ax.plot(t, fm, lw=0.8, label="measured")
    if np.isfinite(fe).any():
        ax.plot(t, fe, lw=0.8, label="estimated")
    for lab, tp in phases.items():
        ax.axvline(tp, color="k", lw=0.5, ls=":")
        ax.text(tp, ax.get_ylim()[1] * 0.95, lab, fontsize=7, rotation=90, va="top")
    ax.set(xlabel="time (s)", ylabel="contact force (gf)", title="Contact force and bands")
    ax.legend(fontsize=7, loc="upper left")
    save(fig, "force.png")

    f_gf = np.where(np.isfinite(fm), fm, fe)
    ok = np.isfinite(f_gf)
    fti = np.concatenate([[0.0], np.cumsum(0.5 * (f_gf[ok][1:] + f_gf[ok][:-1]) * np.diff(t[ok]))]) if ok.sum() > 1 else np.zeros(1)
    fig, ax = plt.subplots(figsize=(9, 3))
    ax.plot(t[ok] if ok.sum() > 1 else [0], fti)
    ax.axhline(400, color="r", ls="--", lw=0.8, label="400 gf·s")
    ax.set(xlabel="time (s)", ylabel="FTI (gf·s)", title="Force-time integral")
    ax.legend(fontsize=7)
    save(fig, "fti.png")

    for name, col, scale, label in (("tip_angle.png", "tip_angle", 180 / math.pi, "tip angle (deg)"),
                                    ("handle.png", "handle", 1e3, "handle (mm)"),
                                    ("frequency.png", "tissue_frequency", 1.0, "tissue frequency estimate (Hz)")):
        fig, ax = plt.subplots(figsize=(9, 3))
        ax.plot(t, s[col] * scale, lw=0.8)
        if col == "handle":
            ax.plot(t, s["handle_setpoint"] * 1e3, lw=0.6, ls="--", label="setpoint")
            ax.legend(fontsize=7)
        ax.set(xlabel="time (s)", ylabel=label)
        save(fig, name)

    summary = {
        "log": str(path), "duration_s": float(t[-1] - t[0]), "phases": phases, "setpoint_gf": setpoint_gf,
        "channels": {ch: sequence_check(m) for ch, m in msgs.items()},
        "metrics": metrics, "plots": plots,
        "rejected": int(measured[-1].get("rejected", 0)),
        "faults_seen": sorted({f for m in measured for f in (m.get("faults") or [])}),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    return summary
