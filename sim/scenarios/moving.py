"""Force control on moving tissue (thesis §6.4): the machinery behind ``moving-wall``,
``freq-step`` and ``cardiac``.

The wall moves along its normal (``sim.tissue`` motion); the slave holds ``setpoint_gf`` in
force mode, with motion compensation on or off (eq 6.2 generalised: Kalman prediction of the
tissue over the actuation delay, fed forward through the inverse static map, force trim on
top). The fixed-handle baseline (Table 6.2's "d = 0" column) is a second run on the same bench
and motion with the handle held still where the thesis placed its sensor: "such that the
pattern of the contact force matches the intermittent contact" — the knob position at which
the tip just touches (1 gf) the wall standing at its mean position, found by creeping the knob
up against the still wall. The wall stands at ``wall_y_mm``, its normal tilted by
``tissue.tilt_deg``; the slave is given that normal turned by ``normal_error_deg``. That
baseline loses contact for much of each cycle, so next to its ratio (``fti_ratio``) stands a
fairer one, ``fti_ratio_equal_mean``: against the fixed handle whose force has the same mean
as the controlled run's (found by a secant search on short fixed-handle runs, then measured
over the evaluation window). An FTI is a mean force times a duration, so that ratio is close
to 1 by construction: what force control buys over a well placed fixed handle is steadiness,
which ``rms_error_equal_mean_gf``, ``in_band_frac_equal_mean`` and ``max_force_equal_mean_gf``
(the same baseline's) show beside the controlled run's own figures. Metrics over the window
[duration − eval_s, duration]; ``force_est_valid_frac`` counts the samples there whose
sensorless estimate was flagged invalid (``force_est_rmse_gf`` is over the valid ones), and
``force_range_match`` the share of the contact time in each force range that the estimate puts
in it too.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from shared.contract.targets import CommandKind, Mode
from shared.units import GF
from sim.config import with_overrides
from sim.scenarios import metrics as M
from sim.scenarios.runner import ClosedLoop, Record
from sim.scenarios.setup import bench_with_wall, build_slave, calibration_for, default_bench
from sim.world import World

COMMON = {"setpoint_gf": 20.0, "feedback": "measured", "compensation": True, "seed": 0, "vision": False,
          "wall_y_mm": 26.0, "tissue.tilt_deg": 0.0, "normal_error_deg": 0.0, "handle0_mm": 14.0, "hold_s": 0.5,
          "baseline": True, "sensors": "camera"}

EQUAL_MEAN_TOL_GF = 0.3
"""The equal-mean baseline's mean force is matched to within this, gf."""


def _check(s: dict) -> None:
    if s["feedback"] not in ("measured", "estimated"):
        raise ValueError(f"--set feedback={s['feedback']}: expected measured or estimated")
    if not 0.0 < s["setpoint_gf"] <= 40.0:
        raise ValueError("--set setpoint_gf: expected a force in (0, 40] gf")
    if not s["duration_s"] > s["eval_s"] > 0:
        raise ValueError("--set duration_s must exceed eval_s > 0")


def run_moving(s: dict, motion: Any, bench_overrides: dict, slave_overrides: dict,
               verbose: bool = False) -> tuple[dict, Record]:
    """Compensated (or not) force-control run + baseline; returns (metrics, compensated record)."""
    _check(s)
    cfg = bench_with_wall(default_bench(), s["wall_y_mm"] * 1e-3, s["tissue.tilt_deg"])
    if bench_overrides:
        cfg = with_overrides(cfg, bench_overrides)
    cal = calibration_for(cfg, verbose=verbose)
    sp = s["setpoint_gf"] * GF
    overrides = dict(slave_overrides)

    world = World(cfg, seed=s["seed"], motion=motion, vision=s["vision"], handle0=s["handle0_mm"] * 1e-3)
    world.force_sensor.bias()
    core = build_slave(world, cfg, feedback=s["feedback"], overrides=overrides, calibration=cal,
                       normal_error_deg=s["normal_error_deg"], sensors=s["sensors"])
    loop = ClosedLoop(world, core, verbose=verbose)
    loop.command(CommandKind.ENABLE)
    loop.run(s["hold_s"], lambda t: (Mode.HOLD, 0.0, False), "hold")
    comp = bool(s["compensation"])
    loop.run(s["duration_s"] - s["hold_s"], lambda t: (Mode.FORCE, sp, comp), "force")
    rec = loop.record()
    t_eval = s["duration_s"] - s["eval_s"]
    ev = rec.window(t_eval)

    out = M.empty()
    out.update(M.force_control_metrics(ev["t"], ev["force"], sp, ev["force_est"], ev["force_est_stamp"],
                                       ev["freq_kf"]))
    out["max_force_gf"] = float(np.max(rec.window(s["hold_s"])["force"])) / GF
    out["freq_true_hz"] = M.late_mean(np.asarray(motion.frequency(ev["t"]), float))
    out["force_est_valid_frac"] = M.estimate_valid_frac(ev["force_est"])
    out["force_range_match"] = M.force_range_match(ev["t"], ev["force"], ev["force_est"], ev["force_est_stamp"])
    out["faults"] = rec.faults
    if s["baseline"]:
        handle_fixed = touch_handle(cfg, s)
        out["fixed_handle_mm"] = handle_fixed * 1e3
        out["fti_fixed_handle_gfs"] = _baseline(cfg, cal, s, motion, handle_fixed, t_eval, verbose)
        out["fti_ratio"] = M.fti_ratio(out["fti_gfs"], out["fti_fixed_handle_gfs"])
        h_eq, f_eq = equal_mean_handle(cfg, s, motion, out["mean_force_gf"] * GF, handle_fixed, t_eval)
        out["equal_mean_handle_mm"] = h_eq * 1e3
        out["fti_equal_mean_gfs"] = M.fti(f_eq[0], f_eq[1])
        out["rms_error_equal_mean_gf"] = M.rms_error_gf(f_eq[1], sp)
        out["in_band_frac_equal_mean"] = M.in_band_frac(f_eq[1])
        out["max_force_equal_mean_gf"] = float(np.max(f_eq[1])) / GF
        out["fti_ratio_equal_mean"] = M.fti_ratio(out["fti_gfs"], out["fti_equal_mean_gfs"])
    return out, rec


def fixed_handle_force(cfg, s: dict, motion: Any, handle: float, t0: float, t1: float,
                       sample_s: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """True contact force (N) sampled every ``sample_s`` over [t0, t1] (s) with the knob held at
    ``handle`` (m) from t = 0 (the chain settled there) on the moving wall: no slave in the loop."""
    world = World(cfg, seed=s["seed"], motion=motion, handle0=handle)
    world.actuator.command(handle, cfg.actuation.max_speed)
    world.advance(t0)
    ts = np.arange(t0, t1 + 1e-9, sample_s)
    f = np.empty(ts.size)
    for i, t in enumerate(ts):
        world.advance(float(t))
        f[i] = world.truth().force_magnitude
    return ts, f


def equal_mean_handle(cfg, s: dict, motion: Any, mean_n: float, handle0: float, t_eval: float,
                      search_s: float = 10.0) -> tuple[float, tuple[np.ndarray, np.ndarray]]:
    """Fixed knob position (m) whose force on the moving wall has mean ``mean_n`` (N) over the
    evaluation window, and that window's (t, force). Secant steps on the mean over the first
    ``search_s`` of the window, bracketed by the stage travel; the last run covers it all."""
    lo, hi = cfg.actuation.stage_min, cfg.actuation.stage_max
    t_end = s["duration_s"]
    t_search = min(t_end, t_eval + search_s)

    def mean_at(h: float) -> float:
        return float(np.mean(fixed_handle_force(cfg, s, motion, h, t_eval, t_search)[1]))

    h0, m0 = handle0, mean_at(handle0)
    h1 = min(hi, handle0 + 1.0e-3)
    m1 = mean_at(h1)
    for _ in range(6):
        if abs(m1 - mean_n) <= EQUAL_MEAN_TOL_GF * GF or m1 == m0:
            break
        h2 = float(np.clip(h1 + (mean_n - m1) * (h1 - h0) / (m1 - m0), lo, hi))
        h0, m0, h1 = h1, m1, h2
        m1 = mean_at(h1)
    return h1, fixed_handle_force(cfg, s, motion, h1, t_eval, t_end)


def touch_handle(cfg, s: dict, touch_gf: float = 1.0) -> float:
    """Knob position (m) at which the tip touches the still wall (at its mean position) with
    ``touch_gf``: creep the knob up, reading the force sensor."""
    world = World(cfg, seed=s["seed"], handle0=s["handle0_mm"] * 1e-3)
    world.force_sensor.bias()
    d = s["handle0_mm"] * 1e-3
    t = 0.0
    while d < cfg.actuation.stage_max:
        world.actuator.command(d, 0.02)
        t += 0.5
        world.advance(t)
        w = world.force_sensor.read()
        if w is not None and w.planar_magnitude > touch_gf * GF:
            return d
        d += 0.0001
    return cfg.actuation.stage_max


def _baseline(cfg, cal, s: dict, motion: Any, handle: float, t_eval: float, verbose: bool) -> float:
    world = World(cfg, seed=s["seed"], motion=motion, vision=False, handle0=s["handle0_mm"] * 1e-3)
    world.force_sensor.bias()
    core = build_slave(world, cfg, feedback="measured", calibration=cal)
    loop = ClosedLoop(world, core, verbose=verbose)
    loop.command(CommandKind.ENABLE)
    loop.run(s["duration_s"], lambda t: (Mode.HANDLE, handle, False), "baseline")
    ev = loop.record().window(t_eval)
    return M.fti(ev["t"], ev["force"])


clean = M.clean
