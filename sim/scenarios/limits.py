"""Per tissue frequency: the actuator's own limit (``oracle``) beside the slave with the force
PID alone and with motion compensation, on the same bench and the same tissue motion.

The scenario is ``cardiac`` (``waveform="cardiac"``: the heartbeat waveform with respiration,
``tissue.resp_mm`` at ``tissue.resp_hz``, or half the heart rate when that is slower) or
``moving-wall`` (``"sine"``), with the amplitude given and estimated force feedback unless
told otherwise; the three figures are force RMS errors (gf) over the scenario's evaluation
window, true force against the setpoint.
"""
from __future__ import annotations

import sys
from typing import Any

from shared.units import GF
from sim.config import with_overrides
from sim.scenarios import cardiac, moving_wall
from sim.scenarios.moving import run_moving
from sim.scenarios.oracle import optimise
from sim.scenarios.setup import bench_with_wall, default_bench
from sim.tissue import RespirationHeartbeat, Sinusoid


def scenario_for(freq_hz: float, waveform: str, amplitude_mm: float, feedback: str,
                 duration_s: float | None = None) -> tuple[dict[str, Any], Any]:
    """(scenario settings, tissue motion) of one ``limits`` row."""
    if waveform == "cardiac":
        s = dict(cardiac.DEFAULTS)
        resp_hz = min(s["tissue.resp_hz"], 0.5 * freq_hz)
        motion = RespirationHeartbeat(heart_amplitude=amplitude_mm * 1e-3, heart_hz=freq_hz,
                                      resp_amplitude=s["tissue.resp_mm"] * 1e-3, resp_hz=resp_hz)
        s["tissue.resp_hz"] = resp_hz
    elif waveform == "sine":
        s = dict(moving_wall.DEFAULTS)
        motion = Sinusoid(amplitude=amplitude_mm * 1e-3, freq_hz=freq_hz)
    else:
        raise ValueError(f"waveform: expected sine or cardiac, got {waveform!r}")
    s.update({"tissue.freq_hz": freq_hz, "tissue.amplitude_mm": amplitude_mm, "feedback": feedback,
              "baseline": False})
    if duration_s is not None:
        s["eval_s"] = s["eval_s"] * duration_s / s["duration_s"]
        s["duration_s"] = duration_s
    return s, motion


def limits_row(freq_hz: float, waveform: str = "cardiac", amplitude_mm: float = 5.0, feedback: str = "estimated",
               duration_s: float | None = None, harmonics: int = 4, refine: int = 2, max_runs: int = 30,
               bench_overrides: dict | None = None, verbose: bool = False) -> dict[str, Any]:
    """One row: oracle, PID-only and compensated RMS error (gf) and their details."""
    s, motion = scenario_for(freq_hz, waveform, amplitude_mm, feedback, duration_s)
    runs = {}
    for name, comp in (("pid", False), ("compensated", True)):
        if verbose:
            print(f"limits {freq_hz:g} Hz: the slave, {name} ...", file=sys.stderr, flush=True)
        out, rec = run_moving({**s, "compensation": comp}, motion, bench_overrides or {}, {})
        runs[name] = (out, rec)
    cfg = bench_with_wall(default_bench(), s["wall_y_mm"] * 1e-3, s["tissue.tilt_deg"])
    if bench_overrides:
        cfg = with_overrides(cfg, bench_overrides)
    t_eval = s["duration_s"] - s["eval_s"]
    if verbose:
        print(f"limits {freq_hz:g} Hz: the oracle ...", file=sys.stderr, flush=True)
    starts = {name: (rec["t"], rec["handle_setpoint"]) for name, (_, rec) in runs.items()}
    orc = optimise(cfg, motion, s["setpoint_gf"] * GF, t_eval, s["duration_s"], starts, K=harmonics,
                   refine_harmonics=refine, max_runs=max_runs, seed=s["seed"], verbose=verbose)
    pid, comp = runs["pid"][0], runs["compensated"][0]
    return {
        "freq_hz": freq_hz, "oracle_rms_gf": orc.rms_gf, "pid_rms_gf": pid["rms_error_gf"],
        "compensated_rms_gf": comp["rms_error_gf"],
        "compensated_over_pid": comp["rms_error_gf"] / pid["rms_error_gf"] if pid["rms_error_gf"] else None,
        "compensated_over_oracle": comp["rms_error_gf"] / orc.rms_gf if orc.rms_gf > 0 else None,
        "pid_in_band_frac": pid["in_band_frac"], "compensated_in_band_frac": comp["in_band_frac"],
        "oracle_in_band_frac": orc.in_band_frac,
        "pid_max_force_gf": pid["max_force_gf"], "compensated_max_force_gf": comp["max_force_gf"],
        "oracle_max_force_gf": orc.max_force_gf,
        "compensated_force_est_rmse_gf": comp["force_est_rmse_gf"],
        "compensated_force_est_valid_frac": comp["force_est_valid_frac"],
        "oracle": {"opt_window_rms_gf": orc.opt_rms_gf, "refined_rms_gf": orc.refined_rms_gf,
                   "harmonics": list(orc.basis), "bench_runs": orc.evaluations, "starts_rms_gf": orc.starts,
                   "speed_limited_frac": orc.speed_limited_frac, "range_limited_frac": orc.range_limited_frac},
        "waveform": waveform, "amplitude_mm": amplitude_mm, "feedback": feedback,
    }
