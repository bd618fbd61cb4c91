"""``freq-step``: the tissue's frequency jumps mid-run (thesis §6.4.3, Fig. 6.16).

0.30 → 0.45 Hz at ``t_step_s`` (default 30 s of 60), 5 mm amplitude; the slave re-estimates
the frequency online (Kalman + direction-change estimator) and re-synchronises.
``tissue.waveform`` is ``sine`` (the thesis' bench) or ``cardiac``; ``tissue.beat_spread``
(share, e.g. 0.1) makes every beat's length vary by up to ± that share (beat-to-beat
heart-rate variability). The force metrics are over the window from the step to the end
(``eval_s`` defaults to it), so they include the transient after the step. Extra keys:
``freq_error_pct`` (Kalman estimate against the true frequency, both averaged over the last
10 s), ``freq_rms_error_pct`` (the same, sample by sample against the instantaneous rate)
and ``freq_dc_hz`` (direction-change estimate at the end). ``resync_cycles``: cycles after the
step until the estimate stays within 3 % of the new frequency."""
from __future__ import annotations

import numpy as np

from sim.scenarios import metrics as M
from sim.scenarios.moving import COMMON, clean, run_moving
from sim.tissue import FrequencyStep

DEFAULTS = {**COMMON, "tissue.freq_hz": 0.30, "tissue.freq2_hz": 0.45, "t_step_s": 30.0,
            "tissue.amplitude_mm": 5.0, "tissue.waveform": "sine", "tissue.beat_spread": 0.0,
            "duration_s": 60.0, "eval_s": 30.0, "baseline": False}


def run(settings: dict, bench_overrides: dict, slave_overrides: dict, verbose: bool = False) -> dict:
    s = settings
    f0, f1 = s["tissue.freq_hz"], s["tissue.freq2_hz"]
    if not s["duration_s"] > s["t_step_s"] > 0:
        raise ValueError("--set t_step_s must lie inside the run")
    if s["tissue.waveform"] not in ("sine", "cardiac"):
        raise ValueError(f"--set tissue.waveform={s['tissue.waveform']}: expected sine or cardiac")
    if not 0.0 <= s["tissue.beat_spread"] < 0.5:
        raise ValueError("--set tissue.beat_spread: expected a share in [0, 0.5)")
    motion = FrequencyStep(f0=f0, f1=f1, t_step=s["t_step_s"], amplitude=s["tissue.amplitude_mm"] * 1e-3,
                           waveform=s["tissue.waveform"], beat_spread=s["tissue.beat_spread"], seed=s["seed"])
    out, rec = run_moving(s, motion, bench_overrides, slave_overrides, verbose)
    out["resync_cycles"] = M.resync_cycles(rec["t"], rec["freq_kf"], s["t_step_s"], f1)
    late = rec.window(s["duration_s"] - min(10.0, s["duration_s"] - s["t_step_s"]))
    f_late = float(np.nanmean(late["freq_kf"]))
    f_true = np.asarray(motion.frequency(late["t"]), float)
    out["freq_est_hz"] = f_late
    out["freq_true_hz"] = float(np.mean(f_true))
    out["freq_error_pct"] = abs(f_late - out["freq_true_hz"]) / out["freq_true_hz"] * 100.0
    ok = np.isfinite(late["freq_kf"])
    out["freq_rms_error_pct"] = float(np.sqrt(np.mean(((late["freq_kf"][ok] - f_true[ok]) / f_true[ok]) ** 2))) * 100.0
    dc = late["freq_dc"][np.isfinite(late["freq_dc"])]
    out["freq_dc_hz"] = float(dc[-1]) if dc.size else None
    before = rec.window(s["t_step_s"] - 5.0, s["t_step_s"])
    out["freq_before_step_hz"] = float(np.nanmean(before["freq_kf"]))
    return clean(out)
