"""Session report from an MCAP log: PNG plots (force with bands, FTI, tip angle, handle,
tissue-frequency estimate) and a JSON summary with the scenario metrics of docs/commands.md.

Phases come from the log's ``session`` metadata (``phases``: JSON list of {"label", "t"}, s
from the session start, as written by ``catheter-master console --script``); the metrics
(``shared.metrics``, the scenarios' implementation) use the ``compensation`` phase (motion
compensation on, after a settling time) and the ``fixed`` phase (handle held fixed on the
same beating tissue) for the FTI ratio, each up to the next phase. Force is the bench
sensor's (``force_measured``) when present, else the estimate; gf.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from master.session_log import read_session
from shared import metrics as M
from shared.bands import EXCESSIVE_GF, INSUFFICIENT_GF
from shared.units import GF

SETTLE_S = 2.0
"""Start of a window ignored by the metrics (transient after a mode change), s."""


def session_metadata(path: str | Path) -> dict:
    with open(path, "rb") as f:
        for md in make_reader(f).iter_metadata():
            if md.name == "session":
                return dict(md.metadata)
    return {}


def measured_series(msgs: list[dict]) -> dict[str, np.ndarray]:
    """Columns of ``slave/measured`` (time from the first message, s; SI values; NaN where null).

    ``tip_age``: how old the camera frame behind the tip pose and the force estimate was when
    the message was published, s."""
    def col(key, f=lambda v: v):
        return np.array([np.nan if m.get(key) is None else f(m[key]) for m in msgs], dtype=float)
    t = np.array([m["stamp"] for m in msgs], dtype=float)
    return {
        "t": t, "seq": np.array([m["seq"] for m in msgs], dtype=float),
        "force_measured": col("force_measured"), "force_estimate": col("force_estimate"),
        "tip_age": col("tip_age"),
        "handle": col("handle"), "handle_setpoint": col("handle_setpoint"),
        "tip_angle": np.array([np.nan if not m.get("tip") else m["tip"][2] for m in msgs], dtype=float),
        "tissue_frequency": col("tissue_frequency"),
        "contact": np.array([bool(m.get("contact")) for m in msgs], dtype=float),
    }


def _window(t: np.ndarray, phases: dict[str, float], label: str, settle: float) -> np.ndarray:
    """Mask of the phase ``label``: from its start + ``settle`` until the next phase starts."""
    if label not in phases:
        return np.zeros_like(t, dtype=bool)
    t0 = phases[label]
    t1 = min((tp for tp in phases.values() if tp > t0), default=math.inf)
    return (t >= t0 + settle) & (t < t1)


def session_metrics(s: dict[str, np.ndarray], phases: dict[str, float], setpoint_gf: float) -> dict:
    """Scenario metrics (the metric keys of docs/commands.md, ``shared.metrics``) from measured columns; ``phases``:
    label → t (s, same origin as s["t"]).

    The force-holding metrics come from the ``compensation`` window, the baseline from the
    ``fixed`` window (the handle held where the tip just touches the tissue), its FTI scaled to
    the compensation window's length. The reference force is the bench sensor's; without one
    the estimate stands in and ``force_est_rmse_gf`` is not applicable."""
    t = s["t"]
    has_sensor = np.isfinite(s["force_measured"])
    force = np.where(has_sensor, s["force_measured"], s["force_estimate"])
    comp = _window(t, phases, "compensation", SETTLE_S) & np.isfinite(force)
    fixed = _window(t, phases, "fixed", SETTLE_S) & np.isfinite(force)
    out = M.empty()
    if comp.sum() >= 2:
        est = s["force_estimate"][comp] if has_sensor[comp].all() else None
        ref = (t[has_sensor], s["force_measured"][has_sensor])
        win = M.force_control_metrics(t[comp], force[comp], setpoint_gf * GF, est, (t - s["tip_age"])[comp],
                                      s["tissue_frequency"][comp], reference=ref)
        out.update({k: v for k, v in win.items() if k in out})
    if np.isfinite(force).any():  # over the whole session, not one window
        out["max_force_gf"] = float(np.nanmax(force)) / GF
        if fixed.sum() >= 2:
            dur_c = float(t[comp][-1] - t[comp][0])
            dur_f = float(t[fixed][-1] - t[fixed][0])
            if dur_f > 0:
                out["fti_fixed_handle_gfs"] = M.fti(t[fixed], force[fixed]) * dur_c / dur_f
                out["fti_ratio"] = M.fti_ratio(out["fti_gfs"], out["fti_fixed_handle_gfs"])
    return M.clean(out)


WINDOW_KEYS = ("rms_error_gf", "mean_force_gf", "max_force_gf", "in_band_frac")


def phase_windows(s: dict[str, np.ndarray], phases: dict[str, float], setpoint_gf: float,
                  labels: tuple[str, ...] | None = None) -> dict[str, dict]:
    """Per script step (label → start, s): the force metrics of its window (from its start +
    ``SETTLE_S`` to the next step): ``rms_error_gf`` (against the session setpoint),
    ``mean_force_gf``, ``max_force_gf``, ``in_band_frac``, ``duration_s``. Steps without a
    force in their window are left out. Force as in ``session_metrics``."""
    t = s["t"]
    force = np.where(np.isfinite(s["force_measured"]), s["force_measured"], s["force_estimate"])
    out: dict[str, dict] = {}
    for label in (labels or tuple(phases)):
        m = _window(t, phases, label, SETTLE_S) & np.isfinite(force)
        if m.sum() < 2:
            continue
        w = M.force_control_metrics(t[m], force[m], setpoint_gf * GF)
        row = {k: w[k] for k in WINDOW_KEYS}
        row["duration_s"] = float(t[m][-1] - t[m][0])
        out[label] = M.clean(row)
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
    metrics["windows"] = phase_windows(s, phases, setpoint_gf)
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

    ripple_figure(s, phases, setpoint_gf, save, plt)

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


RIPPLE_WINDOWS = (("contact", "PID alone"), ("compensation", "with motion compensation"))
"""The windows the ripple figure puts side by side: (script label, legend)."""


def ripple_figure(s: dict[str, np.ndarray], phases: dict[str, float], setpoint_gf: float, save, plt) -> None:
    """``ripple.png``: the force in the uncompensated and the compensated window over the same
    time span from their settled start (left), and the amplitude spectrum of its ripple (right)."""
    t = s["t"]
    force = np.where(np.isfinite(s["force_measured"]), s["force_measured"], s["force_estimate"]) / GF
    fig, (ax_t, ax_f) = plt.subplots(1, 2, figsize=(11, 3.5))
    spans = []
    for label, _ in RIPPLE_WINDOWS:
        m = _window(t, phases, label, SETTLE_S) & np.isfinite(force)
        spans.append(float(t[m][-1] - t[m][0]) if m.sum() > 1 else 0.0)
    span = min(spans) if spans and min(spans) > 0 else None
    for (label, legend), _ in zip(RIPPLE_WINDOWS, spans):
        m = _window(t, phases, label, SETTLE_S) & np.isfinite(force)
        if span is None or m.sum() < 8:
            continue
        tw, fw = t[m] - t[m][0], force[m]
        keep = tw <= span
        tw, fw = tw[keep], fw[keep]
        rms = float(np.sqrt(np.mean((fw - setpoint_gf) ** 2)))
        ax_t.plot(tw, fw, lw=0.8, label=f"{legend}: {rms:.1f} gf RMS")
        # the samples arrive at the loop rate with jitter: resample on a uniform grid first
        dt = float(np.median(np.diff(tw)))
        grid = np.arange(tw[0], tw[-1], dt)
        e = np.interp(grid, tw, fw) - setpoint_gf
        amp = np.abs(np.fft.rfft(e - e.mean())) * 2.0 / max(grid.size, 1)
        ax_f.plot(np.fft.rfftfreq(grid.size, dt), amp, lw=0.8, label=legend)
    ax_t.axhline(setpoint_gf, color="k", lw=0.5, ls="--")
    ax_t.set(xlabel="time in the window (s)", ylabel="contact force (gf)", title="Force ripple")
    ax_f.set(xlabel="frequency (Hz)", ylabel="ripple amplitude (gf)", xlim=(0, 6), title="Ripple spectrum")
    for ax in (ax_t, ax_f):
        if ax.lines:
            ax.legend(fontsize=7)
    save(fig, "ripple.png")
