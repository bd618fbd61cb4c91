"""The calibration pipeline: its cost from a cold cache, and what the slave earns on its file.

    python bench/calibration.py --json [--skip-normal-error] [--skip-timing]

* ``record_s`` / ``fit_s``: wall-clock time of recording a calibration session on the
  simulated bench (``sim.calibration_session.generate_session``) and of fitting it
  (``slave.calibrate.calibrate_session``, the code of ``catheter-slave calibrate``), into a
  fresh temporary directory (what CI pays once on a new machine); ``record_cpu_s`` /
  ``fit_cpu_s`` the process CPU time of each.
* ``held_out``: static-wall with estimated feedback on ``sim.scenarios.walls.HELD_OUT_WALLS`` at
  8, 15 and 25 gf on that file: steady-state error against the true force (gf).
* ``normal_error``: what a misjudged contact normal costs. The slave is given the wall normal
  turned by ±15° (``normal_error_deg``): static-wall estimated feedback at 15 gf on each held-out
  wall (steady-state error, gf) and moving-wall (5 mm, 0.37 Hz) with estimated feedback
  (fti_ratio, in_band_frac, rms_error_gf, force_est_rmse_gf), against 0°.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import _bench  # first: import path

from sim.scenarios import run_scenario
from sim.scenarios.walls import HELD_OUT_WALLS


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _static(cal: str, wall, setpoint: float, normal_error: float = 0.0) -> dict:
    out = run_scenario("static-wall", [f"setpoint_gf={setpoint}", "feedback=estimated", f"wall_y_mm={wall.y_mm}",
                                       f"tissue.tilt_deg={wall.tilt_deg}", f"normal_error_deg={normal_error}"],
                       calibration=cal)
    return {"steady_state_error_gf": out["steady_state_error_gf"], "force_est_rmse_gf": out["force_est_rmse_gf"],
            "faults": out["faults"]}


def _moving(cal: str, normal_error: float = 0.0) -> dict:
    out = run_scenario("moving-wall", ["feedback=estimated", f"normal_error_deg={normal_error}"], calibration=cal)
    return {k: out[k] for k in ("fti_ratio", "in_band_frac", "rms_error_gf", "force_est_rmse_gf", "max_force_gf",
                                "faults")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--skip-normal-error", action="store_true")
    ap.add_argument("--skip-timing", action="store_true", help="fit the cached session instead of recording afresh")
    args = ap.parse_args()
    from shared.calibration import save_calibration
    from sim.calibration_session import generate_session
    from sim.scenarios.calibration import recorded_session
    from sim.scenarios.setup import default_bench
    from slave.calibrate import calibrate_session
    result: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        if args.skip_timing:
            session = recorded_session(default_bench(), verbose=False)
        else:
            print("recording a session ...", file=sys.stderr, flush=True)
            session, result["record_s"], result["record_cpu_s"] = _timed(
                lambda: generate_session(Path(tmp) / "session", default_bench()))
        print("fitting it ...", file=sys.stderr, flush=True)
        (cal, _), result["fit_s"], result["fit_cpu_s"] = _timed(lambda: calibrate_session(session))
        path = str(Path(tmp) / "cal.json")
        save_calibration(cal, path)
        result["held_out"] = {}
        for wall in HELD_OUT_WALLS:
            for sp in (8.0, 15.0, 25.0):
                print(f"static-wall {wall} at {sp:g} gf ...", file=sys.stderr, flush=True)
                r = _static(path, wall, sp)
                result["held_out"][f"y{wall.y_mm:g}_tilt{wall.tilt_deg:g}_{sp:g}gf"] = r["steady_state_error_gf"]
        if not args.skip_normal_error:
            ne: dict = {"static_wall_15gf": {}, "moving_wall": {}}
            for err in (0.0, 15.0, -15.0):
                for wall in HELD_OUT_WALLS:
                    print(f"normal error {err:+g}°: static-wall {wall} ...", file=sys.stderr, flush=True)
                    ne["static_wall_15gf"][f"{err:+g}deg_y{wall.y_mm:g}_tilt{wall.tilt_deg:g}"] = _static(
                        path, wall, 15.0, err)
                print(f"normal error {err:+g}°: moving-wall ...", file=sys.stderr, flush=True)
                ne["moving_wall"][f"{err:+g}deg"] = _moving(path, err)
            result["normal_error"] = ne
    _bench.emit(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
