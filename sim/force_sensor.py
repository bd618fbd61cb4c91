"""Nano17-like force sensor model (the bench's ground-truth force under the tissue).

A reading is the true force the catheter exerts on the tissue, plus a per-axis offset
(random at start-up, drifting as a random walk, and, with ``thermal_drift_n`` > 0, a slow
thermal drift A(1 − exp(−t/τ)) of the gauges warming up, A drawn per axis at start-up),
white noise, quantised to the sensor's resolution (~0.3 gf); ``tare()`` removes the current offset like the RDT bias command. Only
the planar forces (fx, fy) carry load; fz and tz read noise around zero. Pure model: the
caller supplies time and the true force, so it runs at whatever rate the bench samples it
(1 kHz in :class:`sim.world.World`).
"""
from __future__ import annotations

import numpy as np

from sim.config import ForceSensorConfig


class ForceSensorModel:
    """Offset, drift, noise and quantisation of a planar force reading (N)."""

    def __init__(self, cfg: ForceSensorConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.offset = rng.normal(0.0, cfg.bias_n, 3)
        """Current offset on (fx, fy, fz), N."""
        self.tare_value = np.zeros(3)
        self.thermal_amplitude = rng.normal(0.0, cfg.thermal_drift_n, 3) if cfg.thermal_drift_n > 0 else np.zeros(3)
        """Final value A of the thermal drift per axis, N."""
        self._t_last: float | None = None
        self._last_raw = np.zeros(3)

    def sample(self, force: np.ndarray, t: float) -> np.ndarray:
        """Reading (fx, fy, fz) in N at time t (s) for the true planar force ``force`` (2,)."""
        if self._t_last is not None and t > self._t_last and self.cfg.drift_n_per_s > 0:
            self.offset = self.offset + self._rng.normal(0.0, self.cfg.drift_n_per_s * np.sqrt(t - self._t_last), 3)
        self._t_last = t
        raw = np.array([force[0], force[1], 0.0]) + self.offset + self._rng.normal(0.0, self.cfg.noise_n, 3)
        if self.cfg.thermal_drift_n > 0:
            raw += self.thermal(t)
        self._last_raw = raw
        return self._quantise(raw - self.tare_value)

    def thermal(self, t: float) -> np.ndarray:
        """Thermal drift of the offset at time t (s), N."""
        return self.thermal_amplitude * -np.expm1(-max(t, 0.0) / self.cfg.thermal_tau_s)

    def tare(self) -> None:
        """Zero the reading at the current load (uses the last raw sample, noise included)."""
        self.tare_value = self._last_raw.copy()

    def _quantise(self, v: np.ndarray) -> np.ndarray:
        q = self.cfg.resolution_n
        return np.round(v / q) * q if q > 0 else v


__all__ = ["ForceSensorModel"]
