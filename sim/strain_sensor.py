"""Optical strain sensor of thesis ch. 4, simulated from the rod's state.

The sensor (thesis §4.2) is a transmitter/receiver plate and a reflector plate slid over the
catheter at the proximal end of the rigid ablation tip, with two light-receiving fibres
("top" on the bending side, "bottom" opposite) routed back along the sheath to photodiodes.
As the section bends, the plates tilt with respect to the sheath's axis and their spacing
changes; each photodiode's voltage follows. Against the unloaded tip angle the thesis found
each voltage linear (eq 4.1, R² > 0.98), the top fibre more sensitive.

The model reads two things off the rod's unknowns ``q`` (never the tip angle handed over):

* θ_p, the orientation of the proximal end of the rigid tip relative to the sheath axis
  (the last chain angle: the plates ride on the tip), and
* b, the bend over the sensor's gauge length ``gauge_length`` just proximal of the tip
  (θ_t − θ at s = L − gauge), which sets how far the plates' faces open (their spacing), rad.

and gives each fibre's voltage

    v_f = v0_f + s_f·θ_p + c_f·θ_p² + g_f·b + drift_f(t) + noise,                 (shape of eq 4.1)

quantised by the DAQ (``adc_lsb_v``, a PCI-6224-like 16-bit ±10 V input) and clipped to its
range. ``c_f`` is a mild curvature of the photodiode response, ``g_f`` the spacing term that a
free-space calibration cannot separate from the angle (under a tip load the local bend changes
differently from the tip angle), ``drift_f`` a random walk (LED and photodiode warm-up). The
default constants are the thesis' eq 4.1 slopes and intercepts inverted (top −36.12 °/V,
bottom −77.61 °/V).

Pure model: the caller gives the time and the rod state; ``sim.world`` samples it on the
sensor's own clock (``rate_hz``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FIBRES = ("top", "bottom")


@dataclass(frozen=True)
class FibreConfig:
    """Photodiode response of one receiving fibre (V, rad)."""

    v0: float
    """Voltage with the tip straight along the sheath, V."""
    sensitivity: float
    """dv/dθ_p at θ_p = 0, V/rad."""
    curvature: float = 0.0
    """Second-order term, V/rad²."""
    spacing_gain: float = 0.0
    """Voltage per rad of bend over the plate gap, V/rad."""
    noise_v: float = 0.5e-3
    """White noise per sample, V RMS."""
    drift_v_per_sqrt_s: float = 0.1e-3
    """Random-walk drift, V/√s."""


def _thesis_fibre(m_deg_per_v: float, q_deg: float, **kw) -> FibreConfig:
    """Eq 4.1 (φ_deg = m·v + q) inverted: v0 = −q/m, sensitivity = 1/m per rad."""
    return FibreConfig(v0=-q_deg / m_deg_per_v, sensitivity=math.degrees(1.0) / m_deg_per_v, **kw)


@dataclass(frozen=True)
class StrainSensorConfig:
    """The sensor and its acquisition."""

    top: FibreConfig = _thesis_fibre(-36.12, 136.7, curvature=0.01, spacing_gain=-0.3)
    bottom: FibreConfig = _thesis_fibre(-77.61, 275.5, curvature=-0.006, spacing_gain=0.2)
    gauge_length: float = 0.004
    """Length of flexing section the plates span, m."""
    rate_hz: float = 1000.0
    """DAQ sample rate, Hz."""
    adc_lsb_v: float = 20.0 / 2 ** 16
    """Quantisation step, V (16 bits over ±10 V)."""
    adc_range_v: tuple[float, float] = (-10.0, 10.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"strain_sensor.rate_hz must be positive, got {self.rate_hz!r}")
        if not (math.isfinite(self.adc_lsb_v) and self.adc_lsb_v >= 0):
            raise ValueError(f"strain_sensor.adc_lsb_v must be >= 0, got {self.adc_lsb_v!r}")
        lo, hi = self.adc_range_v
        if not (math.isfinite(self.gauge_length) and self.gauge_length > 0):
            raise ValueError(f"strain_sensor.gauge_length must be positive, got {self.gauge_length!r}")
        if not lo < hi:
            raise ValueError("strain_sensor.adc_range_v must be (low, high) with low < high")
        for f in FIBRES:
            c: FibreConfig = getattr(self, f)
            if c.sensitivity == 0 or c.noise_v < 0 or c.drift_v_per_sqrt_s < 0:
                raise ValueError(f"strain_sensor.{f}: need sensitivity != 0, noise_v >= 0, drift >= 0")

    def fibre(self, name: str) -> FibreConfig:
        if name not in FIBRES:
            raise ValueError(f"fibre must be one of {FIBRES}, got {name!r}")
        return getattr(self, name)


def plate_state(q: np.ndarray, segment_length: float, gauge_length: float) -> tuple[float, float]:
    """(θ_p, b) of rod unknowns ``q`` = [δ, ψ, θ_1..θ_N, θ_t] (see :mod:`sim.rod`, segments of
    ``segment_length`` m): the tip's orientation to the sheath axis, and the bend over the
    last ``gauge_length`` m of the flexing section (at least one segment), rad."""
    q = np.asarray(q, dtype=float)
    n_seg = q.size - 3
    m = int(min(max(round(gauge_length / segment_length), 1), n_seg))
    return float(q[-1]), float(q[-1] - q[-1 - m])


def ideal_voltages(cfg: StrainSensorConfig, theta_p: float, bend: float) -> np.ndarray:
    """Noise-free voltages (top, bottom), V, for plate orientation ``theta_p`` and gap bend
    ``bend`` (rad)."""
    out = np.empty(len(FIBRES))
    for i, name in enumerate(FIBRES):
        f = cfg.fibre(name)
        out[i] = f.v0 + f.sensitivity * theta_p + f.curvature * theta_p ** 2 + f.spacing_gain * bend
    return out


class StrainSensorModel:
    """Drift, noise, quantisation and clipping of the two fibre voltages (V)."""

    def __init__(self, cfg: StrainSensorConfig, rng: np.random.Generator, segment_length: float) -> None:
        self.cfg = cfg
        self.segment_length = float(segment_length)
        """Length of one rod segment, m (where the gauge starts)."""
        self._rng = rng
        self._t_last: float | None = None
        self.drift = np.zeros(len(FIBRES))
        """Current drift of each fibre, V."""
        self._noise = np.array([cfg.fibre(f).noise_v for f in FIBRES])
        self._walk = np.array([cfg.fibre(f).drift_v_per_sqrt_s for f in FIBRES])

    def sample(self, q: np.ndarray, t: float) -> np.ndarray:
        """DAQ reading (top, bottom), V, at time ``t`` (s) for rod unknowns ``q``."""
        if self._t_last is not None and t > self._t_last:
            self.drift = self.drift + self._rng.normal(0.0, 1.0, self.drift.shape) * self._walk * math.sqrt(t - self._t_last)
        self._t_last = t
        theta_p, bend = plate_state(q, self.segment_length, self.cfg.gauge_length)
        v = ideal_voltages(self.cfg, theta_p, bend) + self.drift + self._rng.normal(0.0, 1.0, 2) * self._noise
        return self._adc(v)

    def _adc(self, v: np.ndarray) -> np.ndarray:
        lsb = self.cfg.adc_lsb_v
        lo, hi = self.cfg.adc_range_v
        if lsb > 0:
            v = np.round(v / lsb) * lsb
        return np.clip(v, lo, hi)


__all__ = ["FIBRES", "FibreConfig", "StrainSensorConfig", "StrainSensorModel", "plate_state", "ideal_voltages"]
