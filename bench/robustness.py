"""The slave's figures per catheter variant (issue 15): what a harder plant costs it.

    python bench/robustness.py --json [--variants default,catheter2,fr8,worn] [--quick] [--effects]

One row per variant (``sim.config.BENCHES``), the slave calibrated on that variant through its
own sensors (a calibration session recorded on it and fitted by ``catheter-slave calibrate``'s
code, ``sim.scenarios.calibration``, cached):

* ``own``: static-wall with estimated feedback at 8 and 25 gf (``static_8gf_*``,
  ``static_25gf_*``: steady-state error of the true force, the estimate's RMSE and valid share);
  ``contact_detect_force_gf``: the true force when the slave first flagged contact on the 8 gf
  run's slow approach (it seeks the wall at ``approach_rate``); moving-wall (5 mm, 1 Hz) with
  estimated feedback and compensation (``moving_*``: rms_error_gf, force_est_rmse_gf,
  force_est_valid_frac, in_band_frac, max_force_gf); ``rod_solves_failed`` over those runs, and
  the faults; ``must_hold``: the issue's limits on these figures, met or not.
* ``scenario_wall``: where the scenarios' wall stands on that bench (``y_mm``, ``tilt_deg``;
  ``sim.scenarios.walls.scenario_wall``: the 26-mm wall unless the bench's catheter cannot
  reach the must-hold forces there); ``reach_gf``: the largest true force the knob's full
  travel gives on it (the knob crept from 14 mm to the end of its travel, no slave): a
  setpoint above it is out of any controller's reach on that catheter (``within_reach`` says
  which of the setpoints are not).
* ``default_calibration``: the same figures with the slave on the *default* bench's file (what a
  wrong calibration costs); omitted on the default bench itself.
* ``recovered``: what the variant's own calibration recovered of its parameters beside the
  variant file's truth (EI, base rotation and slip stiffness of the tip compliance, the response's
  lag and creep, wall friction; ``force_gain``, the factor fitted on the PRB's force, has no
  counterpart in the plant) and of its free-space behaviour beside the plant's own quasi-static
  sweep (``sim.experiments.static_sweep``): the handle map's angle RMSE over the sweep, the peak
  angle and the half-width of the push/pull loop at mid angle.
* ``effects`` (``--effects``): the ``own`` figures again with each of the variant's effects
  (``sim.scenarios.effects``) switched off in turn, recalibrated on that bench: which effect
  costs a figure.

``--quick`` shortens the moving-wall run (16 s, 8 s evaluated instead of 30/20). Progress on
stderr. Every run goes through ``sim.scenarios.run_scenario`` and its metrics.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import _bench  # first: import path

import numpy as np

from sim.config import BENCHES
from sim.scenarios import run_scenario, variant_bench
from sim.scenarios.effects import effect_off, effects_on
from sim.scenarios.walls import scenario_wall

MUST_HOLD = {"static_8gf_ss_error_gf": ("max", 1.5), "static_25gf_ss_error_gf": ("max", 1.5),
             "moving_force_est_rmse_gf": ("max", 2.5), "moving_in_band_frac": ("min", 0.9)}
"""Issue 15's limits on a variant calibrated on itself."""

MOVING_SETPOINT_GF = 20.0
"""The moving-wall scenario's setpoint (its default), gf."""
MOVING = [f"setpoint_gf={MOVING_SETPOINT_GF:g}", "tissue.freq_hz=1.0", "tissue.amplitude_mm=5", "feedback=estimated", "compensation=on", "baseline=off"]
QUICK_MOVING = ["duration_s=16", "eval_s=8"]


def _say(msg: str) -> None:
    print(f"robustness: {msg}", file=sys.stderr, flush=True)


def _pairs(overrides: dict[str, Any]) -> list[str]:
    import json
    return [f"bench.{k}={json.dumps(v)}" for k, v in overrides.items()]


def figures(bench: str, calibration: str | None, quick: bool, overrides: dict[str, Any] | None = None,
            label: str = "") -> dict[str, Any]:
    """The static-wall and moving-wall figures of one variant on one calibration file (None:
    the variant's own, with ``overrides`` applied to the bench)."""
    extra = _pairs(overrides or {})
    out: dict[str, Any] = {}
    failed = 0
    faults: list = []
    for sp in (8, 25):
        _say(f"{bench}{label}: static-wall {sp} gf, estimated feedback ...")
        r = run_scenario("static-wall", [f"setpoint_gf={sp}", "feedback=estimated", *extra],
                         calibration=calibration, bench=bench)
        out[f"static_{sp}gf_ss_error_gf"] = r["steady_state_error_gf"]
        out[f"static_{sp}gf_force_est_rmse_gf"] = r["force_est_rmse_gf"]
        out[f"static_{sp}gf_force_est_valid_frac"] = r["force_est_valid_frac"]
        if sp == 8:
            out["contact_detect_force_gf"] = r["contact_detect_force_gf"]
        failed += r["rod_solves_failed"]
        faults += r["faults"]
    _say(f"{bench}{label}: moving-wall 5 mm at 1 Hz, compensated, estimated feedback ...")
    r = run_scenario("moving-wall", MOVING + (QUICK_MOVING if quick else []) + extra,
                     calibration=calibration, bench=bench)
    for k in ("rms_error_gf", "force_est_rmse_gf", "force_est_valid_frac", "in_band_frac", "max_force_gf"):
        out[f"moving_{k}"] = r[k]
    out["rod_solves_failed"] = failed + r["rod_solves_failed"]
    out["faults"] = faults + r["faults"]
    return out


REACH_RAMP_MM_S = 0.5
"""Knob speed of the reach ramp, mm/s: slow enough for the creep to follow."""


def reach_gf(bench: str, overrides: dict[str, Any] | None = None, seed: int = 0) -> float:
    """Largest true contact force (gf) on the bench's static-wall wall
    (``sim.scenarios.walls.scenario_wall``) while the knob creeps from 14 mm to the end of its
    travel and rests there (``sim.scenarios.setup.full_travel_force_gf``): what any controller
    could get out of the catheter on that wall."""
    from shared.units import MM
    from sim.scenarios.setup import bench_with_wall, full_travel_force_gf
    wall = scenario_wall("static-wall", bench)
    cfg = bench_with_wall(variant_bench(bench, overrides), wall.y_mm * MM, wall.tilt_deg)
    return full_travel_force_gf(cfg, 14.0 * MM, REACH_RAMP_MM_S * MM, seed)


def must_hold(fig: dict[str, Any]) -> dict[str, bool]:
    """Each of :data:`MUST_HOLD`: met (a missing figure is not met)."""
    out = {}
    for key, (kind, limit) in MUST_HOLD.items():
        v = fig.get(key)
        out[key] = v is not None and (v <= limit if kind == "max" else v >= limit)
    return out


def _pair(fitted: float | None, truth: float | None) -> dict[str, float | None]:
    ratio = fitted / truth if fitted is not None and truth not in (None, 0) else None
    return {"fitted": fitted, "truth": truth, "ratio": ratio}


def _inverse_stiffness(compliance: float | None) -> float | None:
    return 1.0 / compliance if compliance else None


def _loop_half_width_mm(push_h, push_a, pull_h, pull_a, angle: float) -> float:
    """Half the handle gap (mm) between the branches at ``angle`` (each branch monotonic)."""
    hp = np.interp(angle, push_a, push_h)
    order = np.argsort(pull_a)
    hq = np.interp(angle, np.asarray(pull_a)[order], np.asarray(pull_h)[order])
    return float(hp - hq) / 2.0


def recovered(bench: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The variant's own calibration beside the variant file's parameters and the plant's
    quasi-static sweep (see the module docstring)."""
    from sim.experiments import static_sweep
    from sim.scenarios.calibration import bench_calibration
    cfg = variant_bench(bench, overrides)
    cal = bench_calibration(cfg, verbose=True)
    cat, act = cfg.catheter, cfg.actuation
    tc = cal.tip_compliance
    out: dict[str, Any] = {
        "ei_n_m2": _pair(cal.ei, cat.ei),
        "base_rotation_stiffness_n_m_per_rad": _pair(_inverse_stiffness(tc.rotation_rad_per_nm) if tc else None,
                                                     cat.base_rot_stiffness),
        "base_slip_stiffness_n_per_m": _pair(_inverse_stiffness(tc.slip_m_per_n) if tc else None,
                                             cat.base_slip_stiffness),
        "wall_friction": _pair(cal.wall_friction, cfg.tissue.friction),
        "force_gain": cal.force_gain,
    }
    if cal.response is not None:
        out["lag_s"] = _pair(cal.response.lag_s, act.lag_s)
        out["creep_frac"] = _pair(cal.response.creep_frac, act.creep_frac)
        out["creep_s"] = _pair(cal.response.creep_s, act.creep_s)
    sweep = static_sweep(cfg, step_mm=1.0)
    h = np.asarray(sweep["handle_mm"]) * 1e-3
    a = np.radians(sweep["tip_angle_deg"])
    push = np.array([d == "push" for d in sweep["direction"]])
    hmap = cal.handle_map
    fitted = np.where(push, hmap.push.angle(h), hmap.pull.angle(h))
    lo = np.where(push, hmap.push.handle_range[0], hmap.pull.handle_range[0])
    hi = np.where(push, hmap.push.handle_range[1], hmap.pull.handle_range[1])
    inside = (h >= lo) & (h <= hi)                   # each branch where it was fitted
    out["handle_map_rmse_deg"] = float(np.degrees(np.sqrt(np.mean((fitted[inside] - a[inside]) ** 2))))
    out["peak_angle_deg"] = _pair(math.degrees(float(hmap.push.angle(act.stage_max))), math.degrees(float(a.max())))
    mid = 0.5 * (a.min() + a.max())
    grid = np.linspace(*hmap.handle_range, 400)
    out["loop_half_width_mm_at_mid_angle"] = _pair(
        _loop_half_width_mm(grid, hmap.push.angle(grid), grid, hmap.pull.angle(grid), mid) * 1e3,
        _loop_half_width_mm(h[push], a[push], h[~push], a[~push], mid) * 1e3)
    out["plant_plays_mm"] = {"play_base_mm": act.play_base_mm, "play_tip_mm": act.play_tip_mm,
                             "wire_hysteresis_mm": act.wire_hysteresis_mm, "sheath_play_mm": act.sheath_play_mm,
                             "wear_slack_mm_per_m": act.wear_slack_mm_per_m, "wear_age_m": act.wear_age_m}
    return out


def variant_row(bench: str, default_file: str | None, quick: bool, effects: bool) -> dict[str, Any]:
    """One variant's row (see the module docstring)."""
    row: dict[str, Any] = {"variant": bench, "effects_on": effects_on(bench)}
    _say(f"{bench}: its own calibration (recorded on it and fitted, cached) ...")
    row["recovered"] = recovered(bench)
    row["own"] = figures(bench, None, quick)
    row["must_hold"] = must_hold(row["own"])
    _say(f"{bench}: the reach on the scenario wall (knob to full travel, no slave) ...")
    wall = scenario_wall("static-wall", bench)
    row["scenario_wall"] = {"y_mm": wall.y_mm, "tilt_deg": wall.tilt_deg}
    row["reach_gf"] = reach_gf(bench)
    row["within_reach"] = {"static_25gf": row["reach_gf"] >= 25.0,
                           "moving_wall_setpoint": row["reach_gf"] >= MOVING_SETPOINT_GF}
    if default_file is not None and bench != "default":
        row["default_calibration"] = figures(bench, default_file, quick, label=" on the default file")
    if effects:
        row["effects"] = {}
        for effect in row["effects_on"]:
            off = effect_off(effect)
            _say(f"{bench}: {effect} off ({', '.join(off)}): recalibrating on that bench ...")
            recovered(bench, off)               # records and fits it, with progress
            fig = figures(bench, None, quick, off, label=f" without {effect}")
            row["effects"][effect] = {"off": off, "figures": fig, "must_hold": must_hold(fig)}
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the table as one JSON line")
    ap.add_argument("--variants", default=",".join(BENCHES),
                    help=f"comma-separated bench names (default: all of {', '.join(BENCHES)})")
    ap.add_argument("--quick", action="store_true", help="a shorter moving-wall run")
    ap.add_argument("--effects", action="store_true",
                    help="also each variant's figures with each of its effects switched off in turn")
    ap.add_argument("--no-default-calibration", action="store_true",
                    help="skip the column with the slave on the default bench's file")
    args = ap.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in BENCHES]
    if not variants or unknown:
        print(f"robustness: --variants: unknown {', '.join(unknown) or '(none given)'} "
              f"(known: {', '.join(BENCHES)})", file=sys.stderr)
        return 2
    from shared.calibration import save_calibration
    from sim.scenarios.calibration import bench_calibration
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        default_file = None
        if not args.no_default_calibration and any(v != "default" for v in variants):
            _say("the default bench's calibration (for the wrong-calibration column) ...")
            default_file = str(Path(tmp) / "default.json")
            save_calibration(bench_calibration(variant_bench("default"), verbose=True), default_file)
        for v in variants:
            rows.append(variant_row(v, default_file, args.quick, args.effects))
    _bench.emit({"rows": rows, "must_hold": MUST_HOLD, "quick": args.quick,
                 "moving_wall": MOVING + (QUICK_MOVING if args.quick else [])}, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
