"""Calibrate the slave's catheter model on the simulated bench, as one would on the real one.

Everything here is *measured* through the bench's sensors — the camera path (tip pose), the
stage (handle position) and the force sensor under the tissue — never read from the
simulator's parameters:

1. **Handle map** (§6.3.1): the knob is stepped 0 → 21 mm → 0 in free space and left to
   settle; the camera's tip angles give the push and pull branches of the hysteresis map
   (``HysteresisMap.fit_data``, eq 3.12 form).
2. **Handle response** (§6.3.2): a free-space record of the knob following steps and
   sinusoids identifies the lag/creep response (``HandleResponse.fit``), whose phase delay is
   τ_d(f).
3. **PRB 3R** (§3.4): the tip is pressed against the still tissue placed at several heights
   with the knob stepped up through contact; rows (fx, fy, φ_free, x, y, φ) from the force
   sensor, the camera and the handle map go to ``slave.estimation.calibrate.fit_prb`` (the
   §3.4 search, then the spring stiffnesses refined on the sensorless force error along each
   row's measured force direction). The knob steps up through contact and back down, so the
   tip slides both ways along the wall; the lean of the measured force about the wall normal
   gives the tip-tissue friction coefficient (``fit_wall_friction``), which the slave uses to
   turn its estimate along the friction cone's edge that the tip's sliding selects. The
   settled free-space push steps of (1) also give where the free tip sits along the wall
   normal for each tip angle (``fit_free_tip_curve``): the slave's position channel of
   contact detection.

The geometry (flexing length, rigid tip, diameter) is the catheter's nominal one (thesis
ch. 5). ``bench_calibration(cfg)`` caches the result per bench configuration (in memory and as
a JSON file in the system temp directory), because the settle times make a calibration take
a few minutes of simulated time.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from shared.calibration import Calibration, Geometry, PRBParams, from_json, to_json
from sim.config import BenchConfig, with_overrides
from sim.world import World
from slave.estimation.strain import fit_strain_sweep
from slave.estimation.calibrate import fit_free_tip_curve, fit_handle_map, fit_prb, fit_wall_friction, play_angles
from slave.estimation.response import HandleResponse

NOMINAL_GEOMETRY = Geometry(flex_length=0.065, tip_length=0.015, diameter=7.0 / 3.0 * 1e-3)
"""7-Fr ablation catheter: 65 mm flexing section + 15 mm rigid tip (thesis ch. 5)."""
FAR_WALL = 0.5
"""Tissue height (m) out of reach: free space."""
CACHE_VERSION = 8


@dataclass(frozen=True)
class BenchCalibration:
    """What the calibration yields: the file-able calibration, the handle response, a report."""

    calibration: Calibration
    response: HandleResponse
    report: dict[str, Any]
    wall_friction: float = 0.0
    """Coulomb friction coefficient μ of the tip on the tissue (measured lean of the force)."""
    free_tip_curve: tuple[float, ...] = ()
    """Push-branch free tip position along the wall normal vs tip angle (polynomial, m/rad)."""

    def to_dict(self) -> dict[str, Any]:
        return {"calibration": json.loads(to_json(self.calibration)), "response": self.response.to_dict(),
                "report": self.report, "wall_friction": self.wall_friction,
                "free_tip_curve": list(self.free_tip_curve)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "BenchCalibration":
        return cls(from_json(json.dumps(d["calibration"])), HandleResponse.from_dict(d["response"]), d["report"],
                   float(d["wall_friction"]), tuple(float(c) for c in d["free_tip_curve"]))


class _Bench:
    """A World plus a clock, read like the real bench: handle, camera frames, force sensor."""

    def __init__(self, cfg: BenchConfig, seed: int, handle0: float = 0.0) -> None:
        self.w = World(cfg, seed=seed, handle0=handle0)
        self.fps = cfg.camera.fps
        self.w.force_sensor.bias()
        self.log: list[tuple[float, ...]] = []

    def run(self, seconds: float, target: Callable[[float], float] | float) -> None:
        """Advance frame by frame, commanding ``target`` (m, or a function of t), logging
        (t_frame, handle_at_frame, x, y, phi, fx, fy, v_top, v_bottom) for every fresh camera
        frame (the strain sensor's voltages read then)."""
        w = self.w
        step = w.cfg.sim.step_s
        sub = max(1, int(round(1.0 / (4 * self.fps * step))))  # ~4 commands per camera frame
        n = int(round(seconds / step / sub))
        last_stamp = None
        hist_t: list[float] = []
        hist_d: list[float] = []
        t_next = w.t
        for _ in range(n):
            goal = target(w.t) if callable(target) else target
            w.actuator.command(float(goal), 0.02)
            t_next += sub * step
            w.advance(t_next + 0.5 * step)
            hist_t.append(w.t)
            hist_d.append(w.actuator.read().position)
            obs = w.tracker.latest()
            wr = w.force_sensor.read()
            if obs is None or obs.stamp == last_stamp:
                continue
            last_stamp = obs.stamp
            d_at = float(np.interp(obs.stamp, hist_t, hist_d))
            fx, fy = (-wr.fx, -wr.fy) if wr is not None else (math.nan, math.nan)
            sv = w.strain_sensor.read()
            self.log.append((obs.stamp, d_at, *obs.tip, fx, fy, *(sv.volts if sv is not None else (math.nan,) * 2)))

    def window(self, seconds: float) -> np.ndarray:
        """Log rows of the last ``seconds``."""
        arr = np.asarray(self.log, float)
        return arr[arr[:, 0] >= arr[-1, 0] - seconds]


def _progress(msg: str, enabled: bool) -> None:
    if enabled:
        print(f"calibration: {msg}", file=sys.stderr, flush=True)


def measure_handle_map(cfg: BenchConfig, seed: int = 0, settle_s: float = 5.0, verbose: bool = False
                       ) -> tuple[Any, dict[str, Any], np.ndarray]:
    """Push/pull branches from a settled free-space step sweep (camera angles); also returns
    the free-space rows (0, 0, φ, x, y, φ) of the bent steps for the PRB fit. The report's
    ``strain`` entry holds the sweep's settled strain voltages (``strain_maps`` fits them)."""
    free = with_overrides(cfg, {"tissue.point": [cfg.tissue.point[0], FAR_WALL]})
    bench = _Bench(free, seed)
    lo, hi = cfg.actuation.stage_min, cfg.actuation.stage_max
    up = np.concatenate([[lo], np.arange(max(lo, 0.006), hi - 1e-9, 0.001), [hi]])
    steps = [(d, 1) for d in up] + [(d, -1) for d in up[-2::-1]]
    d_all, phi_all, dir_all, free_rows, volts = [], [], [], [], []
    for i, (d, sign) in enumerate(steps):
        bench.run(settle_s, d)
        rows = bench.window(0.5)
        volts.append(np.mean(rows[:, 7:9], axis=0))
        d_all.append(float(np.mean(rows[:, 1])))
        phi_all.append(float(np.mean(rows[:, 4])))
        dir_all.append(sign)
        if phi_all[-1] > math.radians(10.0):
            free_rows.append((0.0, 0.0, phi_all[-1], float(np.mean(rows[:, 2])), float(np.mean(rows[:, 3])),
                              phi_all[-1]))
        if i % 10 == 0:
            _progress(f"handle map step {i + 1}/{len(steps)}", verbose)
    d_arr, phi_arr, dirs = np.asarray(d_all), np.asarray(phi_all), np.asarray(dir_all)
    # the first and last point of each branch belong to both (no motion reversal there)
    push = dirs > 0
    pull_idx = np.flatnonzero(~push)
    push_d = d_arr[push]
    push_phi = phi_arr[push]
    # after the reversal at full travel the tip holds its angle until the knob has taken up
    # the play: those steps lie between the branches (the play operator covers them), so the
    # pull branch starts where the angle has clearly left the top
    top = phi_arr[push][-1]
    moving = phi_arr[pull_idx] < top - math.radians(2.0)
    pull_d = d_arr[pull_idx][moving]
    pull_phi = phi_arr[pull_idx][moving]
    hd = np.concatenate([push_d, pull_d])
    ha = np.concatenate([push_phi, pull_phi])
    hs = np.concatenate([np.ones_like(push_d), -np.ones_like(pull_d)])
    hmap = fit_handle_map(hd, ha, hs)
    report = {"handle_map_rmse_deg": {
        "push": math.degrees(hmap.push.report.rmse) if hmap.push.report else None,
        "pull": math.degrees(hmap.pull.report.rmse) if hmap.pull.report else None},
        "handle_map_width_deg": math.degrees(hmap.width()),
        "strain": {"handle": d_all, "angle": phi_all, "direction": dir_all, "volts": np.asarray(volts).tolist()}}
    return hmap, report, np.asarray(free_rows, float)


def strain_maps(sweep: dict[str, Any]) -> dict:
    """The strain sensor's maps (``fit_strain_sweep``) from the settled free-space sweep."""
    return fit_strain_sweep(sweep["volts"], sweep["angle"], sweep["handle"], np.asarray(sweep["direction"]) > 0)


def measure_response(cfg: BenchConfig, hmap: Any, seed: int = 1, verbose: bool = False
                     ) -> HandleResponse:
    """Lag/creep response from a free-space record: steps, then sinusoids at 0.1-0.6 Hz."""
    free = with_overrides(cfg, {"tissue.point": [cfg.tissue.point[0], FAR_WALL]})
    bench = _Bench(free, seed, handle0=0.014)
    bench.run(4.0, 0.014)
    start = len(bench.log)
    for d in (0.017, 0.013, 0.018):
        bench.run(4.0, d)
    for f in (0.1, 0.25, 0.4, 0.6):
        t0 = bench.w.t
        bench.run(2.0 / f if f > 0.15 else 10.0, lambda t, f=f, t0=t0: 0.0155 + 0.003 * math.sin(2 * math.pi * f * (t - t0)))
    _progress("response record done, fitting", verbose)
    rows = np.asarray(bench.log[start:], float)
    t, d, phi = rows[:, 0], rows[:, 1], rows[:, 4]
    phi0 = float(phi[0])
    return HandleResponse.fit(t, d, phi, lambda de: play_angles(hmap, de, phi0))


def measure_contact_rows(cfg: BenchConfig, hmap: Any, response: HandleResponse, seed: int = 2,
                         walls: tuple[float, ...] = (0.026, 0.033, 0.040), settle_s: float = 4.0,
                         verbose: bool = False) -> np.ndarray:
    """Rows (fx, fy, phi_free, x, y, phi) pressing the still tissue at several heights."""
    rows = []
    for wi, y_wall in enumerate(walls):
        wcfg = with_overrides(cfg, {"tissue.point": [cfg.tissue.point[0], y_wall]})
        bench = _Bench(wcfg, seed + wi, handle0=0.010)
        bench.run(3.0, 0.010)
        # find contact by creeping up, then step beyond it
        d = 0.010
        while d < cfg.actuation.stage_max:
            bench.run(0.25, d)
            r = bench.window(0.1)
            if np.hypot(r[-1, 5], r[-1, 6]) > 3 * 9.80665e-3:
                break
            d += 0.0002
        # back off well below contact (past the play), then step up on the push branch only
        d_contact = d - 0.0005
        start = max(d_contact - 0.005, 0.0)
        bench.run(settle_s, start)
        phi_free_state = float(hmap.pull.angle(start))
        phi_free_state = float(hmap.step(start, phi_free_state))
        for k, dd in enumerate(np.arange(d_contact - 0.002, min(d_contact + 0.0045, cfg.actuation.stage_max), 0.0005)):
            bench.run(settle_s, float(dd))
            r = bench.window(0.5)
            fx, fy = float(np.mean(r[:, 5])), float(np.mean(r[:, 6]))
            if math.hypot(fx, fy) > 55 * 9.80665e-3:
                break
            # free angle the same handle history gives (play operator on the push branch)
            phi_free_state = float(hmap.step(float(np.mean(r[:, 1])), phi_free_state))
            rows.append((fx, fy, phi_free_state, float(np.mean(r[:, 2])), float(np.mean(r[:, 3])),
                         float(np.mean(r[:, 4]))))
        # and back down: the tip slides the other way along the wall, so wall friction turns
        # the force to the other edge of its cone (rows for both sliding directions)
        top = float(np.mean(bench.window(0.5)[:, 1]))
        for dd in np.arange(top - 0.0005, d_contact - 0.003, -0.0005):
            bench.run(settle_s, float(dd))
            r = bench.window(0.5)
            fx, fy = float(np.mean(r[:, 5])), float(np.mean(r[:, 6]))
            if math.hypot(fx, fy) < 1 * 9.80665e-3:
                break
            phi_free_state = float(hmap.step(float(np.mean(r[:, 1])), phi_free_state))
            rows.append((fx, fy, phi_free_state, float(np.mean(r[:, 2])), float(np.mean(r[:, 3])),
                         float(np.mean(r[:, 4]))))
        _progress(f"contact rows at wall {y_wall * 1e3:.0f} mm: {len(rows)} so far", verbose)
    return np.asarray(rows, float)


def calibrate(cfg: BenchConfig, seed: int = 0, verbose: bool = False) -> BenchCalibration:
    """Run the three calibration experiments on a bench configuration."""
    hmap, rep, free_rows = measure_handle_map(cfg, seed, verbose=verbose)
    _progress("handle map fitted", verbose)
    response = measure_response(cfg, hmap, seed + 1, verbose=verbose)
    _progress(f"response lag {response.lag_s:.3f} s creep {response.creep_frac:.2f}/{response.creep_s:.2f} s", verbose)
    rows = measure_contact_rows(cfg, hmap, response, seed + 2, verbose=verbose)
    normal = math.atan2(cfg.tissue.normal[1], cfg.tissue.normal[0])  # set-up geometry, as the slave knows it
    mu = fit_wall_friction(rows, normal)
    # the free rows run up the push branch to the largest angle, then down the pull branch
    curve = fit_free_tip_curve(free_rows[:int(np.argmax(free_rows[:, 5])) + 1], normal)
    model, ei, prb_rep = fit_prb(np.vstack([rows, free_rows]), NOMINAL_GEOMETRY, direction=None)
    strain = strain_maps(rep.pop("strain"))
    rep["strain_angle_rmse_deg"] = {k: math.degrees(f.angle_of_voltage.report.rmse) for k, f in strain.items()}
    cal = Calibration(catheter_id="cath0", geometry=NOMINAL_GEOMETRY, ei=ei,
                      prb=PRBParams(gamma=model.gamma, k_theta=model.k_theta), handle_map=hmap, strain=strain,
                      source="fitted on the simulated bench (sim.scenarios.calibration)")
    report = {**rep, **prb_rep, "response": response.to_dict(), "wall_friction": mu}
    return BenchCalibration(cal, response, report, mu, curve)


_MEMO: dict[str, BenchCalibration] = {}


def _key(cfg: BenchConfig) -> str:
    blob = json.dumps({"v": CACHE_VERSION, "cfg": cfg.to_dict()}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def bench_calibration(cfg: BenchConfig, verbose: bool = True) -> BenchCalibration:
    """``calibrate(cfg)``, cached per configuration (memory, then a temp-dir JSON file)."""
    key = _key(with_overrides(cfg, {}))
    if key in _MEMO:
        return _MEMO[key]
    path = Path(tempfile.gettempdir()) / f"catheter-bench-calibration-{key}.json"
    if path.exists():
        try:
            bc = BenchCalibration.from_dict(json.loads(path.read_text()))
            _MEMO[key] = bc
            return bc
        except (ValueError, KeyError, json.JSONDecodeError):
            pass
    _progress("no cached calibration for this bench; calibrating (a minute or two)", verbose)
    bc = calibrate(cfg, verbose=verbose)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(bc.to_dict()))
    os.replace(tmp, path)
    _MEMO[key] = bc
    return bc
