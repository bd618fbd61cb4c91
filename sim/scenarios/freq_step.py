"""``freq-step``: the tissue's frequency jumps mid-run (thesis §6.4.3, Fig. 6.16).

0.30 → 0.45 Hz at ``t_step_s`` (default 30 s of 60), 5 mm amplitude; the slave re-estimates
the frequency online (Kalman + direction-change estimator) and re-synchronises. Extra keys:
``freq_error_pct`` (Kalman estimate vs the new frequency over the last 10 s) and
``freq_dc_hz`` (direction-change estimate at the end). ``resync_cycles``: cycles after the
step until the estimate stays within 3 % of the new frequency."""
from __future__ import annotations

import numpy as np

from sim.scenarios import metrics as M
from sim.scenarios.moving import COMMON, clean, run_moving
from sim.tissue import FrequencyStep

DEFAULTS = {**COMMON, "tissue.freq_hz": 0.30, "tissue.freq2_hz": 0.45, "t_step_s": 30.0,
            "tissue.amplitude_mm": 5.0, "duration_s": 60.0, "eval_s": 20.0, "baseline": False}


def run(settings: dict, bench_overrides: dict, slave_overrides: dict, verbose: bool = False) -> dict:
    s = settings
    f0, f1 = s["tissue.freq_hz"], s["tissue.freq2_hz"]
    if not s["duration_s"] > s["t_step_s"] > 0:
        raise ValueError("--set t_step_s must lie inside the run")
    motion = FrequencyStep(f0=f0, f1=f1, t_step=s["t_step_s"], amplitude=s["tissue.amplitude_mm"] * 1e-3)
    out, rec = run_moving(s, motion, bench_overrides, slave_overrides, verbose)
    out["resync_cycles"] = M.resync_cycles(rec["t"], rec["freq_kf"], s["t_step_s"], f1)
    late = rec.window(s["duration_s"] - min(10.0, s["duration_s"] - s["t_step_s"]))
    f_late = float(np.nanmean(late["freq_kf"]))
    out["freq_est_hz"] = f_late
    out["freq_error_pct"] = abs(f_late - f1) / f1 * 100.0
    dc = late["freq_dc"][np.isfinite(late["freq_dc"])]
    out["freq_dc_hz"] = float(dc[-1]) if dc.size else None
    before = rec.window(s["t_step_s"] - 5.0, s["t_step_s"])
    out["freq_before_step_hz"] = float(np.nanmean(before["freq_kf"]))
    return clean(out)
