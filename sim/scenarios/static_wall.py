"""``static-wall``: regulate the contact force on a still wall (thesis ch. 4, Figs 4.10/4.11/4.16).

The tip starts in free space below the wall; at t = ``hold_s`` the master asks for
``setpoint_gf`` in force mode; the slave seeks the wall, detects contact from the tip angle
departing from its free-space value and regulates the force through the handle with
``feedback`` = ``measured`` (force sensor) or ``estimated`` (sensorless, from the camera).
The wall stands at ``wall_y_mm`` with its normal tilted by ``tissue.tilt_deg``; the slave is
given that normal turned by ``normal_error_deg`` (an operator's misjudged normal).
Metrics over the last ``eval_s`` seconds; settling and overshoot from the first contact.
Extra keys: ``force_est_valid_frac``, ``force_est_rmse_contact_gf`` (the estimate's RMSE over
the frames in contact), ``force_range_match`` (per force range, the share of the contact time
in it that the estimate puts in it too), ``settling_s``, ``overshoot_gf``,
``contact_detect_force_gf`` (true force when the slave first flagged contact),
``mean_force_gf``; with the strain sensor (``sensors`` = ``strain`` or ``camera+strain``)
``strain_angle_rmse_deg`` and ``strain_angle_max_err_deg`` (its tip angle against the true
one, over the whole run).
"""
from __future__ import annotations


import numpy as np

from shared.contract.targets import CommandKind, Mode
from shared.units import GF
from sim.scenarios import metrics as M
from sim.scenarios.runner import ClosedLoop
from sim.scenarios.setup import bench_with_wall, build_slave, default_bench
from sim.world import World

DEFAULTS = {"setpoint_gf": 15.0, "feedback": "measured", "duration_s": 8.0, "seed": 0, "vision": False,
            "wall_y_mm": 26.0, "tissue.tilt_deg": 0.0, "normal_error_deg": 0.0, "handle0_mm": 14.0,
            "hold_s": 0.5, "eval_s": 2.0, "sensors": "camera"}


def run(settings: dict, bench_overrides: dict, slave_overrides: dict, verbose: bool = False) -> dict:
    s = settings
    if s["feedback"] not in ("measured", "estimated"):
        raise ValueError(f"--set feedback={s['feedback']}: expected measured or estimated")
    if not 0.0 < s["setpoint_gf"] <= 40.0:
        raise ValueError("--set setpoint_gf: expected a force in (0, 40] gf")
    cfg = bench_with_wall(default_bench(), s["wall_y_mm"] * 1e-3, s["tissue.tilt_deg"])
    if bench_overrides:
        from sim.config import with_overrides
        cfg = with_overrides(cfg, bench_overrides)
    world = World(cfg, seed=s["seed"], vision=s["vision"], handle0=s["handle0_mm"] * 1e-3)
    world.force_sensor.bias()  # the bench operator zeroes the sensor with the tip in free space
    core = build_slave(world, cfg, feedback=s["feedback"], overrides=slave_overrides, verbose=verbose,
                       normal_error_deg=s["normal_error_deg"], sensors=s["sensors"])
    loop = ClosedLoop(world, core, verbose=verbose)
    loop.command(CommandKind.ENABLE)
    sp = s["setpoint_gf"] * GF
    loop.run(s["hold_s"], lambda t: (Mode.HOLD, 0.0, False), "hold")
    loop.run(s["duration_s"] - s["hold_s"], lambda t: (Mode.FORCE, sp, False), "force")
    rec = loop.record()
    return metrics(rec, sp, s["duration_s"] - s["eval_s"], s["hold_s"])


def metrics(rec, sp: float, t_eval: float, t_force: float) -> dict:
    out = M.empty()
    t, f = rec["t"], rec["force"]
    active = rec.window(t_force)
    ev = rec.window(t_eval)
    out["steady_state_error_gf"] = abs(float(np.mean(ev["force"])) - sp) / GF
    out["rms_error_gf"] = M.rms_error_gf(ev["force"], sp)
    out["max_force_gf"] = float(np.max(f)) / GF
    out["fti_gfs"] = M.fti(ev["t"], ev["force"])
    out["in_band_frac"] = M.in_band_frac(active["force"])
    out["contact_loss_frac"] = M.contact_loss_frac(active["force"])
    out["force_est_rmse_gf"] = M.estimate_rmse_gf(t, f, rec["force_est"], rec["force_est_stamp"])
    out["force_est_rmse_contact_gf"] = M.estimate_rmse_gf(t, f, rec["force_est"], rec["force_est_stamp"],
                                                          contact_only=True)
    out["force_est_valid_frac"] = M.estimate_valid_frac(active["force_est"])
    out["force_range_match"] = M.force_range_match(t, f, rec["force_est"], rec["force_est_stamp"])
    out["mean_force_gf"] = float(np.mean(ev["force"])) / GF
    out["settling_s"] = M.settling(active["t"], active["force"], sp, max(1.0 * GF, 0.05 * sp))
    out["overshoot_gf"] = M.overshoot_gf(active["force"], sp)
    flagged = rec["contact_est"] > 0.5
    out["contact_detect_force_gf"] = float(f[np.argmax(flagged)]) / GF if flagged.any() else None
    out["steady_state_error_est_gf"] = (abs(float(np.nanmean(ev["force_est"])) - float(np.mean(ev["force"]))) / GF
                                        if np.isfinite(ev["force_est"]).any() else None)
    out["contact_flagged"] = bool(flagged.any())
    err = rec["strain_angle"] - rec["tip_angle"]
    if np.isfinite(err).any():
        err = err[np.isfinite(err)]
        out["strain_angle_rmse_deg"] = float(np.degrees(np.sqrt(np.mean(err ** 2))))
        out["strain_angle_max_err_deg"] = float(np.degrees(np.max(np.abs(err))))
    out["faults"] = rec.faults
    return {k: (M.finite_or_none(v) if isinstance(v, float) else v) for k, v in out.items()}
