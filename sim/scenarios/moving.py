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
``tissue.tilt_deg``; the slave is given that normal turned by ``normal_error_deg``. Metrics over
the window [duration − eval_s, duration].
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
          "baseline": True}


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
                       normal_error_deg=s["normal_error_deg"])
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
    out["faults"] = rec.faults
    if s["baseline"]:
        handle_fixed = touch_handle(cfg, s)
        out["fixed_handle_mm"] = handle_fixed * 1e3
        out["fti_fixed_handle_gfs"] = _baseline(cfg, cal, s, motion, handle_fixed, t_eval, verbose)
        out["fti_ratio"] = M.fti_ratio(out["fti_gfs"], out["fti_fixed_handle_gfs"])
    return out, rec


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
