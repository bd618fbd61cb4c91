"""Chapter 4 on the simulated bench: eq 4.3's handle → tip-angle map, contact detection
(§4.5.1, Fig. 4.9) and force regulation at 5/10/15 gf with measured (Fig. 4.10),
strain-estimated (Fig. 4.11) and visually estimated (Fig. 4.16) feedback."""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shared.reference import thesis_value  # noqa: E402
from sim.reproduce.context import TRAIN_SEED, Context  # noqa: E402
from sim.reproduce.rows import row, unavailable  # noqa: E402

SETPOINTS_GF = (5.0, 10.0, 15.0)
SLOW_APPROACH_RAD_S = math.radians(2.0)
"""Free-angle speed of the contact-detection approach: the thesis moved the handle slowly
until the tip touched the sensor (the scenario's own approach is 8°/s)."""


def eq_4_3(ctx: Context) -> list[dict]:
    """Eq 4.3 (= eq 3.12): the power-law map fitted to the calibration session's free-space sweep."""
    cal, report = ctx.calibration()
    cmd = f"{ctx.session_command(TRAIN_SEED)}; catheter-slave calibrate DIR/session.json -o cal.json --json"
    b_thesis = thesis_value("handle_to_angle_eq3_12.b")
    rows = []
    for branch in ("push", "pull"):
        m = getattr(cal.handle_map, branch)
        rep = report["handle_map"].get(branch, {})
        rows.append(row(f"eq-4.3/{branch}/exponent_b", f"exponent b of Φ = a(d+1)^b + c fitted to the {branch} branch",
                        b_thesis, m.b, "", {"min": 2.0},
                        "steeper than quadratic: little bend below ~8 mm, then fast (the thesis' 3.535 is another "
                        "catheter)", cmd, fitted=True,
                        note="the bench's curvature map exponent was identified with sim/identify.py"))
        rows.append(row(f"eq-4.3/{branch}/rmse_deg", f"RMS residual of the fitted map, {branch} branch", None,
                        rep.get("rmse_deg"), "deg", {"max": 2.0}, "the form describes the sweep to within 2°", cmd))
    _plot_map(ctx, cal)
    return rows


def _plot_map(ctx: Context, cal) -> None:
    free, _ = ctx.measured(TRAIN_SEED)
    d = np.array([m.handle for m in free]) * 1e3
    phi = np.degrees([m.tip[2] for m in free])
    push = np.array([m.direction == "push" for m in free])
    grid = np.linspace(0, d.max(), 200)
    a, b, c = (thesis_value(f"handle_to_angle_eq3_12.{k}") for k in "abc")
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    ax.plot(d[push], phi[push], "o", ms=4, label="bench, push (camera)")
    ax.plot(d[~push], phi[~push], "s", ms=4, label="bench, pull (camera)")
    ax.plot(grid, np.degrees(cal.handle_map.push.angle(grid * 1e-3)), "-", label="fitted eq 4.3, push")
    ax.plot(grid, np.degrees(cal.handle_map.pull.angle(grid * 1e-3)), "-", label="fitted eq 4.3, pull")
    t = grid[grid <= 8.0]
    ax.plot(t, a * (t + 1) ** b + c, "k:", label="thesis eq 4.3 (its catheter)")
    ax.set_xlabel("knob displacement d (mm)")
    ax.set_ylabel("free tip angle Φ (°)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(ctx.figure("eq-4.3.png", "Eq 4.3: the handle → tip-angle map of the bench's calibration sweep",
                           "eq-4.3"), dpi=90)
    plt.close(fig)


def _regulation(ctx: Context, item: str, label: str, settings: dict, thesis_key: str, tol: float, why: str,
                figure: str) -> list[dict]:
    thesis = thesis_value(thesis_key)
    rows, got = [], []
    for sp in SETPOINTS_GF:
        m, cmd, err = ctx.scenario("static-wall", {"setpoint_gf": sp, **settings})
        rid = f"{item}/{sp:g}gf/steady_state_error_gf"
        what = f"steady-state error of the true force against {sp:g} gf, {label} feedback"
        if m is None:
            rows.append(unavailable(rid, what, thesis, "gf", {"max": tol}, why, cmd, err))
        else:
            rows.append(row(rid, what, thesis, m["steady_state_error_gf"], "gf", {"max": tol}, why, cmd))
        got.append(None if m is None else m["steady_state_error_gf"])
    if any(v is not None for v in got):
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        x = np.arange(len(SETPOINTS_GF))
        ax.bar(x - 0.2, [thesis] * len(x), 0.4, label="thesis (bound)")
        ax.bar(x + 0.2, [v if v is not None else 0.0 for v in got], 0.4, label="simulated bench")
        ax.set_xticks(x, [f"{sp:g} gf" for sp in SETPOINTS_GF])
        ax.set_ylabel("steady-state error (gf)")
        ax.set_title(f"{label} feedback", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(ctx.figure(figure, f"{item}: force regulation on a still wall, {label} feedback", item), dpi=90)
        plt.close(fig)
    return rows


def fig_4_10(ctx: Context) -> list[dict]:
    """Fig. 4.10: regulation with the force sensor's reading fed back; and §4.5.1's contact
    detection from the tip angle on the same approaches."""
    bound = thesis_value("force_control_ch4.measured_feedback_steady_error_gf_below")
    rows = _regulation(ctx, "fig-4.10", "measured", {"feedback": "measured"},
                       "force_control_ch4.measured_feedback_steady_error_gf_below", bound,
                       f"the thesis: steady-state error below {bound:g} gf", "fig-4.10.png")
    contact = thesis_value("fig4_9_contact_detection.contact_force_below_gf")
    m, cmd, err = ctx.scenario("static-wall", {"setpoint_gf": 5.0, "feedback": "measured", "duration_s": 14.0,
                                               "slave.force.approach_rate": SLOW_APPROACH_RAD_S})
    rows.append(row("fig-4.10/contact-detection/detect_force_gf",
                    "Fig. 4.9 / §4.5.1: true force when the slave first flags contact, seeking the wall slowly "
                    f"({math.degrees(SLOW_APPROACH_RAD_S):.0f}°/s of free angle)", contact,
                    m["contact_detect_force_gf"] if m else None, "gf", {"max": contact},
                    f"the thesis flags contact below {contact:g} gf", cmd, note=err))
    return rows


def fig_4_11(ctx: Context) -> list[dict]:
    """Fig. 4.11: regulation on the force estimated from the strain sensor's tip angle."""
    bound = thesis_value("force_control_ch4.measured_feedback_steady_error_gf_below")
    return _regulation(ctx, "fig-4.11", "strain-estimated", {"feedback": "estimated", "sensors": "strain"},
                       "force_control_ch4.measured_feedback_steady_error_gf_below", bound,
                       f"as with measured feedback: below {bound:g} gf", "fig-4.11.png")


def fig_4_16(ctx: Context) -> list[dict]:
    """Fig. 4.16: regulation on the force estimated from rendered camera frames."""
    thesis = thesis_value("force_control_ch4.visual_feedback_steady_error_gf")
    return _regulation(ctx, "fig-4.16", "visually estimated", {"feedback": "estimated", "vision": True},
                       "force_control_ch4.visual_feedback_steady_error_gf", 2 * thesis,
                       f"twice the thesis' {thesis:g} gf: a different catheter and camera", "fig-4.16.png")


PRODUCERS = (
    ("eq-4.3", eq_4_3),
    ("fig-4.10", fig_4_10),
    ("fig-4.11", fig_4_11),
    ("fig-4.16", fig_4_16),
)
__all__ = ["PRODUCERS"]
