"""Frequency-dependent handle→tip delay τ_d(f) (thesis §6.3.2, Table 6.1 / Figs 6.9, 6.12).

Identified on the bench from a frequency-response sweep (rows with ``freq_hz`` and
``delay_s``, as ``catheter-sim frequency-response`` prints them); between and beyond the
measured frequencies τ_d is interpolated linearly and held at the end values.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DelayModel:
    """τ_d(f) table: frequencies (Hz, increasing) and delays (s)."""

    freqs_hz: tuple[float, ...]
    delays_s: tuple[float, ...]

    def __post_init__(self) -> None:
        f = np.asarray(self.freqs_hz, float)
        d = np.asarray(self.delays_s, float)
        if f.ndim != 1 or f.size == 0 or f.shape != d.shape:
            raise ValueError("delay model: freqs_hz and delays_s must be equal-length, non-empty")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(d))):
            raise ValueError("delay model: values must be finite")
        if np.any(np.diff(f) <= 0):
            raise ValueError("delay model: freqs_hz must be strictly increasing")
        if np.any(d < 0):
            raise ValueError("delay model: delays_s must be ≥ 0")

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping[str, float]]) -> "DelayModel":
        """From frequency-response rows (``freq_hz``, ``delay_s``); non-finite rows are skipped."""
        pairs = sorted((float(r["freq_hz"]), float(r["delay_s"])) for r in rows
                       if math.isfinite(float(r["freq_hz"])) and math.isfinite(float(r["delay_s"])))
        merged: dict[float, list[float]] = {}
        for f, d in pairs:
            merged.setdefault(f, []).append(d)
        fs = tuple(sorted(merged))
        return cls(fs, tuple(float(np.mean(merged[f])) for f in fs))

    @classmethod
    def constant(cls, delay_s: float) -> "DelayModel":
        return cls((1.0,), (float(delay_s),))

    def delay(self, freq_hz: float) -> float:
        """τ_d (s) at ``freq_hz``; the lowest-frequency delay when the frequency is unknown."""
        if freq_hz is None or not math.isfinite(freq_hz):
            return float(self.delays_s[0])
        return float(np.interp(freq_hz, self.freqs_hz, self.delays_s))

    def to_dict(self) -> dict[str, list[float]]:
        return {"freqs_hz": list(self.freqs_hz), "delays_s": list(self.delays_s)}
