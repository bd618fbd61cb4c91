"""How far the on-line predicted free tip pose is from the tracked one, in free space.

    python bench/pose_free_error.py --json [--bench default]

The calibration session's free-space frequency record (the knob driven in sinusoids of rising
frequency, the tracked tip every frame, ``session["response_record"]``) is replayed through the
slave's ``ForceEstimator`` as on line (the knob at 2 ms steps through ``advance``, each frame
through ``update``); at every frame the free pose it predicts (``pose_force.free_pose``: the
predicted free angle, the handle, its rate with the wire drag) is compared with the tracked tip.
Figures (mm, degrees), per frequency segment and overall:

* ``pos_rms_mm``: RMS of the position error |p_tracked − p_predicted|;
* ``angle_rms_deg``: RMS of the tip angle error (what ``Estimation.free_angle_sigma`` stands for);
* ``unexplained_rms_mm``: per-axis RMS of the position error left once the angle error is taken
  along the free curve's tangent (``pose_force.free_tangent``): the part the pose estimate's
  residual covariance carries as ``Estimation.pose_free_position_sigma``; the camera's noise
  is included (the session's camera).
* ``drag_off``: the same with the wire drag's shift left out (rate 0), for comparison.
"""
from __future__ import annotations

import argparse
import math

import _bench  # first: import path

import numpy as np


def replay(cal, record: dict, use_drag: bool = True) -> dict[str, np.ndarray]:
    """Per-frame tracked and predicted free poses of the record (see the module docstring)."""
    from shared.devices import TipObservation
    from slave.estimation import pose_force
    from slave.estimation.force import ForceEstimator, free_rate
    from slave.estimation.model import CatheterModel

    model = CatheterModel(cal)
    est = ForceEstimator(model)
    t = np.asarray(record["t"], dtype=float)
    handle = np.asarray(record["handle"], dtype=float)
    tip = np.asarray(record["tip"], dtype=float)
    grid = np.arange(t[0], t[-1] + 1e-9, 0.002)
    h_grid = np.interp(grid, t, handle)
    j = 0
    rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
    prev: tuple[float, float] | None = None
    for k in range(len(t)):
        while j < len(grid) and grid[j] <= t[k] + 1e-12:
            est.advance(float(grid[j]), float(h_grid[j]))
            j += 1
        if not np.all(np.isfinite(tip[k])):
            continue
        e = est.update(TipObservation(tuple(float(v) for v in tip[k]), float(t[k])))
        phi_free = e.free_angle
        if k < est.config.startup_frames or not math.isfinite(phi_free):
            prev = (float(t[k]), phi_free)
            continue
        rate = free_rate(prev[1], phi_free, float(t[k]) - prev[0]) if (prev and use_drag) else 0.0
        prev = (float(t[k]), phi_free)
        h_eff = est.effective_handle(float(t[k]))
        pred = pose_force.free_pose(model, phi_free, h_eff, rate)
        tan = pose_force.free_tangent(model, phi_free, h_eff, rate)
        rows.append((float(t[k]), tip[k], pred, tan))
    return {"t": np.array([r[0] for r in rows]), "tip": np.array([r[1] for r in rows]),
            "pred": np.array([r[2] for r in rows]), "tangent": np.array([r[3] for r in rows])}


def figures(rep: dict[str, np.ndarray], sel: np.ndarray) -> dict[str, float]:
    err = rep["tip"][sel] - rep["pred"][sel]
    unexplained = err[:, :2] - err[:, 2:3] * rep["tangent"][sel, :2]
    return {"frames": int(sel.sum()),
            "pos_rms_mm": float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1))) * 1e3),
            "pos_max_mm": float(np.max(np.hypot(err[:, 0], err[:, 1])) * 1e3),
            "angle_rms_deg": float(np.degrees(np.sqrt(np.mean(err[:, 2] ** 2)))),
            "unexplained_rms_mm": float(np.sqrt(np.mean(unexplained ** 2)) * 1e3),
            "unexplained_x_rms_mm": float(np.sqrt(np.mean(unexplained[:, 0] ** 2)) * 1e3),
            "unexplained_y_rms_mm": float(np.sqrt(np.mean(unexplained[:, 1] ** 2)) * 1e3)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--bench", default="default")
    args = ap.parse_args(argv)
    import json

    from sim.scenarios import variant_bench
    from sim.scenarios.calibration import bench_calibration, recorded_session

    cfg = variant_bench(args.bench)
    cal = bench_calibration(cfg, verbose=False)
    session = json.loads(recorded_session(cfg, verbose=False).read_text())
    record = session["response_record"]
    out: dict = {}
    for key, drag in (("drag_on", True), ("drag_off", False)):
        rep = replay(cal, record, drag)
        segs = {f"{s['freq_hz']:g}_hz": figures(rep, (rep["t"] >= s["t0"]) & (rep["t"] < s["t1"]))
                for s in record.get("segments", [])}
        out[key] = {"all": figures(rep, np.ones(len(rep["t"]), dtype=bool)), "segments": segs}
    _bench.emit(out, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
