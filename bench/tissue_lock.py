"""Heart-rate lock and tracking of the slave's tissue-motion filter, open loop, against the
simulator's motion truth (``sim.tissue``).

The filter gets what the fast camera path gives it: the tissue position every frame (30 fps)
with the camera's Gaussian noise, stamped with the exposure time. Cases:

* ``lock``: cardiac waveform with respiration (the ``cardiac`` scenario's motion: 5 mm
  heartbeat, 2 mm breathing at 0.2 Hz, respiratory sinus arrhythmia) at each heart rate;
  ``lock_s`` is when the estimate enters ±3 % of the true instantaneous rate for good,
  ``freq_error_pct`` the mean estimate against the mean rate over the last 10 s,
  ``freq_rms_error_pct`` sample by sample against the instantaneous rate;
* ``step``: cardiac waveform whose rate jumps 0.9 → 1.4 Hz at 30 s (``resync_cycles``, as the
  ``freq-step`` scenario counts them);
* ``hrv``: the same step with every beat's length varying by up to ±10 %.

    python bench/tissue_lock.py [--json] [--freq F ...] [--seed S]
"""
from __future__ import annotations

import argparse

import _bench  # noqa: F401  (import path)
import numpy as np

from shared.metrics import resync_cycles
from sim.tissue import FrequencyStep, RespirationHeartbeat
from slave.estimation.tissue import TissueMotionEstimator

FPS = 30.0
NOISE_M = 0.3 * 0.2e-3
"""The fast camera path's tissue noise: 0.3 px at 0.2 mm/px."""


def feed(motion, seconds: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, estimated frequency, confidence) after each frame."""
    rng = np.random.default_rng(seed)
    est = TissueMotionEstimator()
    ts = np.arange(0.0, seconds, 1.0 / FPS)
    zs = np.asarray(motion.position(ts), float) + rng.normal(0.0, NOISE_M, ts.size)
    fe = np.empty(ts.size)
    conf = np.empty(ts.size)
    for i, (t, z) in enumerate(zip(ts, zs)):
        e = est.update(float(z), float(t))
        fe[i], conf[i] = e.frequency_hz, e.confidence
    return ts, fe, conf


def tracking(ts: np.ndarray, fe: np.ndarray, f_true: np.ndarray, t_from: float) -> dict:
    late = ts >= ts[-1] - 10.0
    bad = np.flatnonzero(~(np.abs(fe - f_true) <= 0.03 * f_true) & (ts >= t_from))
    return {"lock_s": float(ts[bad[-1] + 1] - t_from) if bad.size and bad[-1] + 1 < ts.size else
            (0.0 if not bad.size else None),
            "freq_error_pct": float(abs(np.mean(fe[late]) - np.mean(f_true[late])) / np.mean(f_true[late]) * 100),
            "freq_rms_error_pct": float(np.sqrt(np.mean(((fe[late] - f_true[late]) / f_true[late]) ** 2)) * 100)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--freq", type=float, nargs="+", default=[0.3, 0.5, 0.8, 1.0, 1.3, 1.6, 2.0])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out: dict = {}
    for f in args.freq:
        m = RespirationHeartbeat(heart_amplitude=5e-3, heart_hz=f, resp_amplitude=2e-3, resp_hz=0.2)
        ts, fe, conf = feed(m, 40.0, args.seed)
        row = tracking(ts, fe, np.asarray(m.frequency(ts), float), 0.0)
        row["confident_s"] = float(ts[np.argmax(conf >= 0.5)]) if np.any(conf >= 0.5) else None
        out[f"lock/{f:g}Hz"] = row
    for name, spread in (("step", 0.0), ("hrv", 0.1)):
        m = FrequencyStep(0.9, 1.4, 30.0, 5e-3, waveform="cardiac", beat_spread=spread, seed=args.seed)
        ts, fe, _ = feed(m, 60.0, args.seed)
        row = tracking(ts, fe, np.asarray(m.frequency(ts), float), 30.0)
        row["resync_cycles"] = float(resync_cycles(ts, fe, 30.0, 1.4))
        out[name] = row
    _bench.emit(out, args.json)


if __name__ == "__main__":
    main()
