"""Tip angle from the optical strain sensor (thesis ch. 4), and its calibration.

Each receiving fibre's voltage maps linearly to the tip angle (eq 4.1, ``VoltageAngleMap``)
and, in free space, the handle maps to the voltage by a cubic (eq 4.2, ``HandleVoltageMap``).
``fit_strain`` fits both per fibre from a free-space sweep: the camera's tip angle (the
reference the thesis used) and the handle, against the voltages averaged at each settled
step. ``StrainAngle`` turns a voltage sample into one tip angle: each fibre's eq 4.1 angle,
fused by inverse variance (the fit residual of each map plus its voltage noise through the
slope), then averaged over a short window of samples (the sensor is sampled faster than the
estimator needs). The estimate carries its standard deviation.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from shared.analog import AnalogSample
from shared.models.maps import HandleVoltageMap, StrainFiber, VoltageAngleMap

FIBRE_NAMES = ("top", "bottom")


def fit_strain(volts: np.ndarray, angle: np.ndarray, handle: np.ndarray | None = None,
               channels: Sequence[str] = FIBRE_NAMES, handle_degree: int = 3) -> dict[str, StrainFiber]:
    """Per-fibre maps from a free-space sweep.

    Parameters
    ----------
    volts : (n, len(channels)) voltages, V, one row per settled step
    angle : (n,) tip angle at each step, rad (the camera's)
    handle : (n,) handle displacement, m, or None to skip eq 4.2
    channels : fibre names of the columns ("top", "bottom")

    Returns ``{name: StrainFiber}`` for the calibration file's ``strain`` section."""
    v = np.asarray(volts, dtype=float)
    phi = np.asarray(angle, dtype=float)
    if v.ndim != 2 or v.shape[1] != len(channels) or v.shape[0] != phi.shape[0]:
        raise ValueError(f"volts must be (n, {len(channels)}) with one row per angle, got {v.shape} and {phi.shape}")
    unknown = set(channels) - set(FIBRE_NAMES)
    if unknown:
        raise ValueError(f"channels: unknown fibre(s) {sorted(unknown)} (known: {FIBRE_NAMES})")
    out = {}
    for i, name in enumerate(channels):
        aov = VoltageAngleMap.fit(v[:, i], phi)                                            # eq 4.1
        voh = None
        if handle is not None:
            d = np.asarray(handle, dtype=float)
            voh = HandleVoltageMap.fit(d, v[:, i], degree=handle_degree)                   # eq 4.2
        out[name] = StrainFiber(angle_of_voltage=aov, voltage_of_handle=voh)
    return out


def fit_strain_sweep(volts: np.ndarray, angle: np.ndarray, handle: np.ndarray, push: np.ndarray,
                     channels: Sequence[str] = FIBRE_NAMES) -> dict[str, StrainFiber]:
    """The calibration file's ``strain`` section from a settled free-space sweep: eq 4.1 from
    every step (the voltage-angle relation has no knob branch), eq 4.2 from the push branch's
    steps (``push``: boolean mask; the handle-voltage relation follows the knob's hysteresis)."""
    v, phi, d = (np.asarray(a, dtype=float) for a in (volts, angle, handle))
    push = np.asarray(push, dtype=bool)
    by_angle = fit_strain(v, phi, None, channels)
    by_handle = fit_strain(v[push], phi[push], d[push], channels)
    return {k: StrainFiber(by_angle[k].angle_of_voltage, by_handle[k].voltage_of_handle) for k in by_angle}


@dataclass(frozen=True)
class StrainReading:
    """The strain sensor's tip angle at one instant."""

    angle: float
    """Tip angle, rad (base frame)."""
    sigma: float
    """Its standard deviation, rad."""
    stamp: float
    """Stamp of the newest sample in the average, s."""
    samples: int
    """Samples averaged."""


class StrainAngle:
    """Fused, windowed tip angle from a calibration's ``strain`` maps and a source's channels.

    ``noise_v``: per-sample voltage noise assumed for the fusion weights (V RMS); ``window``:
    samples averaged."""

    def __init__(self, fibres: Mapping[str, StrainFiber], channels: Sequence[str], window: int = 10,
                 noise_v: float = 1e-3) -> None:
        use = [(i, name) for i, name in enumerate(channels) if name in fibres]
        if not use:
            raise ValueError(f"no calibrated fibre among the source's channels {tuple(channels)} "
                             f"(calibrated: {tuple(fibres)})")
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"window must be an int >= 1, got {window!r}")
        self._idx = np.array([i for i, _ in use])
        maps = [fibres[n].angle_of_voltage for _, n in use]
        self._slope = np.array([m.slope for m in maps])
        self._offset = np.array([m.offset for m in maps])
        fit_var = np.array([(m.report.rmse if m.report is not None else 0.0) ** 2 for m in maps])
        noise_var = (self._slope * noise_v) ** 2
        var = fit_var + noise_var
        self._w = (1.0 / var) / np.sum(1.0 / var)
        self._fit_sigma = float(math.sqrt(self._w ** 2 @ fit_var))
        """σ of the fused angle from the maps' fit residuals, rad (a bias: does not average down)."""
        self._noise_sigma = float(math.sqrt(self._w ** 2 @ noise_var))
        """Per-sample σ of the fused angle from voltage noise, rad."""
        self.fibres = tuple(n for _, n in use)
        self._buf: deque[float] = deque(maxlen=window)
        self._last_stamp: float | None = None

    def angle_of(self, volts: Sequence[float]) -> float:
        """Fused eq 4.1 tip angle (rad) of one sample's voltages (V), in the source's channel order."""
        v = np.asarray(volts, dtype=float)[self._idx]
        return float(self._w @ (self._slope * v + self._offset))                           # eq 4.1

    def update(self, sample: AnalogSample | None) -> StrainReading | None:
        """Take the newest sample (a repeat of the last one is ignored); the windowed reading,
        or None before the first finite sample."""
        if sample is not None and (self._last_stamp is None or sample.stamp > self._last_stamp):
            self._last_stamp = sample.stamp
            phi = self.angle_of(sample.volts)
            if math.isfinite(phi):
                self._buf.append(phi)
        if not self._buf:
            return None
        n = len(self._buf)
        # the fit residual is a bias shared by the window's samples; only noise averages down
        sigma = math.hypot(self._fit_sigma, self._noise_sigma / math.sqrt(n))
        return StrainReading(angle=float(np.mean(self._buf)), sigma=sigma,
                             stamp=float(self._last_stamp), samples=n)

    def reset(self) -> None:
        self._buf.clear()
        self._last_stamp = None


class StrainHistory:
    """Recent strain readings, to read the angle at a camera frame's exposure time (the frame
    arrives a frame or two late; the strain sample is fresh)."""

    def __init__(self, span_s: float = 0.5) -> None:
        self._span = float(span_s)
        self._t: deque[float] = deque()
        self._a: deque[float] = deque()
        self._s: deque[float] = deque()

    def push(self, r: StrainReading) -> None:
        if self._t and r.stamp <= self._t[-1]:
            return
        self._t.append(r.stamp)
        self._a.append(r.angle)
        self._s.append(r.sigma)
        while self._t and self._t[0] < r.stamp - self._span:
            self._t.popleft()
            self._a.popleft()
            self._s.popleft()

    def at(self, t: float) -> tuple[float, float] | None:
        """(angle, sigma) interpolated at ``t`` (s); None outside the span held."""
        if not self._t or t < self._t[0] or t > self._t[-1] + 0.05:
            return None
        ts = np.fromiter(self._t, float, len(self._t))
        return float(np.interp(t, ts, np.fromiter(self._a, float, len(self._a)))), float(self._s[-1])


def fuse_angles(camera: float, camera_sigma: float, strain: float, strain_sigma: float) -> tuple[float, float]:
    """Inverse-variance fusion of two tip angles (rad): (angle, sigma)."""
    wc, ws = 1.0 / camera_sigma ** 2, 1.0 / strain_sigma ** 2
    return (wc * camera + ws * strain) / (wc + ws), math.sqrt(1.0 / (wc + ws))


__all__ = ["fit_strain", "fit_strain_sweep", "StrainAngle", "StrainReading", "StrainHistory", "fuse_angles", "FIBRE_NAMES"]
