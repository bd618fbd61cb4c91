"""``moving-wall``: a sinusoidally moving wall (thesis §6.4.2, Fig. 6.14, Table 6.2).

Default 5 mm amplitude at 0.37 Hz, the wall placed so that a fixed handle gives intermittent
contact; setpoint 20 gf; FTI ratio against the fixed-handle baseline. See ``moving``."""
from __future__ import annotations

from sim.scenarios.moving import COMMON, clean, run_moving
from sim.tissue import Sinusoid

DEFAULTS = {**COMMON, "tissue.freq_hz": 0.37, "tissue.amplitude_mm": 5.0, "duration_s": 30.0, "eval_s": 20.0}


def run(settings: dict, bench_overrides: dict, slave_overrides: dict, verbose: bool = False) -> dict:
    s = settings
    motion = Sinusoid(amplitude=s["tissue.amplitude_mm"] * 1e-3, freq_hz=s["tissue.freq_hz"])
    out, _ = run_moving(s, motion, bench_overrides, slave_overrides, verbose)
    return clean(out)
