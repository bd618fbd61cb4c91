"""Chapter 3 on the simulated bench: Table 3.2 (the catheter PRB 3R found by the §3.4 parameter
search and its tip errors) and §3.5.3 (contact force from the tip angle and the handle)."""
from __future__ import annotations

import numpy as np

from shared.reference import thesis_value
from sim.reproduce.context import HELD_OUT_SEED, TRAIN_SEED, Context
from sim.reproduce.rows import row

ERROR_FACTOR = 1.5
"""Error rows pass within this multiple of the thesis' worst dataset: a different catheter on a
different bench is not expected to match the thesis' figure exactly, only its order."""


def _truth_tips(ctx: Context, seed: int) -> np.ndarray:
    t = ctx.truth(seed)
    return np.array([s["tip"] for s in t["free_space"]] + [s["tip"] for s in t["loaded"]], dtype=float)


def table_3_2(ctx: Context) -> list[dict]:
    """The calibration file's PRB 3R (search + polish on the training session) against the
    simulator's tip poses, on the held-out session's loaded samples and, marked fitted, on
    the training session's."""
    from slave.calibrate import online_rest, prb_pose_errors
    cal, _ = ctx.calibration()
    g = cal.prb
    note = (f"fitted γ = ({', '.join(f'{v:.2f}' for v in g.gamma)}), k_θ = ({', '.join(f'{v:.2f}' for v in g.k_theta)});"
            f" thesis ch. 3: γ = (0.05, 0.4, 0.5, 0.05), k_θ = (3.298, 2.052, 4.515)")
    cmd = (f"{ctx.session_command(TRAIN_SEED)}; catheter-slave calibrate DIR/session.json -o cal.json; then the PRB "
           f"of cal.json against a session recorded with --seed {HELD_OUT_SEED} (tests/test_calibrate.py)")
    rows = []
    worst_pos = max(thesis_value(f"table3_2_catheter_prb_rmse.{d}.pos_mm") for d in "AB")
    worst_ang = max(thesis_value(f"table3_2_catheter_prb_rmse.{d}.angle_deg") for d in "AB")
    for seed, case, fitted in ((HELD_OUT_SEED, "held-out", False), (TRAIN_SEED, "training", True)):
        free, loaded = ctx.measured(seed)
        truth = _truth_tips(ctx, seed)[len(free):]
        err = prb_pose_errors(cal.model, loaded, online_rest(cal, loaded), truth)
        what = f"{case} session, {err['n']} loaded samples"
        rows.append(row(f"table-3.2/{case}/pos_rmse_mm", f"PRB 3R tip position RMSE, {what}",
                        thesis_value("table3_2_catheter_prb_rmse.A.pos_mm"), err["tip_rmse_mm"], "mm",
                        {"max": ERROR_FACTOR * worst_pos}, f"{ERROR_FACTOR} × the thesis' worst dataset "
                        f"({worst_pos} mm)", cmd, fitted, note=note))
        rows.append(row(f"table-3.2/{case}/angle_rmse_deg", f"PRB 3R tip angle RMSE, {what}",
                        thesis_value("table3_2_catheter_prb_rmse.A.angle_deg"), err["angle_rmse_deg"], "deg",
                        {"max": ERROR_FACTOR * worst_ang}, f"{ERROR_FACTOR} × the thesis' worst dataset "
                        f"({worst_ang}°)", cmd, fitted))
    return rows


def sec_3_5_3(ctx: Context) -> list[dict]:
    """The slave's on-line estimate (free angle from the handle map, PRB inverse from the tip
    angle) while the force sensor regulates 5 and 10 gf on a still wall (the thesis: ≤ 10 gf)."""
    thesis = thesis_value("force_from_angle_ch3.rmse_gf")
    rows = []
    for sp in (5.0, 10.0):
        m, cmd, err = ctx.scenario("static-wall", {"setpoint_gf": sp, "feedback": "measured"})
        rows.append(row(f"sec-3.5.3/{sp:g}gf/force_rmse_gf",
                        f"RMS error of the force estimated from tip angle and handle, holding {sp:g} gf", thesis,
                        m["force_est_rmse_gf"] if m else None, "gf", {"max": ERROR_FACTOR * thesis},
                        f"{ERROR_FACTOR} × the thesis' {thesis} gf", cmd, note=err))
    return rows


PRODUCERS = (
    ("table-3.2", table_3_2),
    ("sec-3.5.3", sec_3_5_3),
)
