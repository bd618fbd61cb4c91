"""Sensing on line (issue 12's figures): the slave's force estimate on walls the calibration did
not use, through rendered frames and the slave's vision, feedback estimated.

    python bench/sensing.py --json [--fast-camera] [--tilts 0 15 30] [--setpoints 5 8 25 40]
                            [--slave estimation.pose_fusion=true]

* ``static``: one row per wall tilt × setpoint (static-wall on the scenario wall, which no
  calibration press touches): ``steady_state_error_gf`` (mean true force against the setpoint
  over the last 2 s), ``force_est_rmse_contact_gf`` (estimate against the true force over the
  frames in contact), ``force_est_valid_frac`` and ``force_range_match``.
* ``moving``: moving-wall, 5 mm at 1 Hz, one row per setpoint: 20 gf with motion compensation,
  and 30 gf without it (``--excessive-setpoint``): the knob's travel caps a still wall's force
  near 32 gf, so only the beat, left uncompensated, drives the force into the excessive range
  that the force-range class must recognise too. ``force_est_rmse_gf``,
  ``force_est_valid_frac``, ``force_range_match``, ``rms_error_gf``, ``in_band_frac``,
  ``max_force_gf``.

``--fast-camera`` uses the scenarios' fast camera (marker centroids with pixel noise) instead of
rendered frames. Progress goes to stderr.
"""
from __future__ import annotations

import argparse
import sys

import _bench  # first: import path

from sim.scenarios import run_scenario


def _row(out: dict, keys: tuple[str, ...]) -> dict:
    return {k: out.get(k) for k in keys}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--fast-camera", action="store_true", help="the fast camera model instead of rendered frames")
    ap.add_argument("--tilts", type=float, nargs="+", default=[0.0, 15.0, 30.0], help="wall tilts, degrees")
    ap.add_argument("--setpoints", type=float, nargs="+", default=[5.0, 8.0, 25.0, 40.0], help="gf")
    ap.add_argument("--moving-setpoint", type=float, default=20.0, help="moving-wall setpoint with compensation, gf")
    ap.add_argument("--excessive-setpoint", type=float, default=30.0,
                    help="moving-wall setpoint without compensation, gf (the beat drives the force past 35 gf)")
    ap.add_argument("--skip-moving", action="store_true")
    ap.add_argument("--slave", nargs="+", default=[], metavar="KEY=VALUE",
                    help="slave config overrides for every run, e.g. estimation.pose_fusion=true")
    args = ap.parse_args(argv)
    extra = [f"slave.{kv}" for kv in args.slave]
    setpoints = [*args.setpoints, args.moving_setpoint, args.excessive_setpoint]
    if any(not 0 < s <= 40 for s in setpoints) or any(not -45 <= t <= 45 for t in args.tilts):
        print("error: setpoints must lie in (0, 40] gf and tilts in [-45, 45] degrees", file=sys.stderr)
        return 2
    vision = "false" if args.fast_camera else "true"
    static = []
    for tilt in args.tilts:
        for sp in args.setpoints:
            print(f"static-wall tilt {tilt:g} deg, {sp:g} gf", file=sys.stderr, flush=True)
            out = run_scenario("static-wall", [f"setpoint_gf={sp}", "feedback=estimated", f"tissue.tilt_deg={tilt}",
                                               f"vision={vision}", *extra])
            static.append({"tilt_deg": tilt, "setpoint_gf": sp, **_row(out, (
                "steady_state_error_gf", "force_est_rmse_contact_gf", "force_est_valid_frac", "force_range_match",
                "contact_detect_force_gf", "faults"))})
    moving = []
    rows = [] if args.skip_moving else [(args.moving_setpoint, True), (args.excessive_setpoint, False)]
    for sp, comp in rows:
        print(f"moving-wall 5 mm, 1 Hz, {sp:g} gf, compensation {'on' if comp else 'off'}", file=sys.stderr, flush=True)
        out = run_scenario("moving-wall", ["feedback=estimated", "tissue.freq_hz=1.0", "tissue.amplitude_mm=5",
                                           f"setpoint_gf={sp}", f"vision={vision}", "baseline=false",
                                           f"compensation={comp}", *extra])
        moving.append({"setpoint_gf": sp, "compensation": comp, **_row(out, (
            "force_est_rmse_gf", "force_est_valid_frac", "force_range_match", "rms_error_gf", "in_band_frac",
            "max_force_gf", "faults"))})
    emit_rows = {"camera": "fast" if args.fast_camera else "rendered", "slave": args.slave, "static": static,
                 "moving": moving}
    _bench.emit(emit_rows, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
