"""``cardiac``: a heart-like wall — cardiac harmonic waveform, respiration and heart-rate
variability (respiratory sinus arrhythmia) — under force control with compensation.

``tissue.freq_hz`` is the mean heart rate (default 0.6 Hz: the thesis' catheter could not be
actuated above ~0.65 Hz, §6.5.1), ``tissue.amplitude_mm`` the heartbeat's half excursion,
``tissue.resp_mm`` the breathing's. No must-hold figures: a stress case for the model."""
from __future__ import annotations

from sim.scenarios.moving import COMMON, clean, run_moving
from sim.tissue import RespirationHeartbeat

DEFAULTS = {**COMMON, "tissue.freq_hz": 0.6, "tissue.amplitude_mm": 2.5, "tissue.resp_mm": 2.0,
            "tissue.resp_hz": 0.2, "duration_s": 40.0, "eval_s": 25.0}


def run(settings: dict, bench_overrides: dict, slave_overrides: dict, verbose: bool = False) -> dict:
    s = settings
    motion = RespirationHeartbeat(heart_amplitude=s["tissue.amplitude_mm"] * 1e-3, heart_hz=s["tissue.freq_hz"],
                                  resp_amplitude=s["tissue.resp_mm"] * 1e-3, resp_hz=s["tissue.resp_hz"])
    out, _ = run_moving(s, motion, bench_overrides, slave_overrides, verbose)
    return clean(out)
