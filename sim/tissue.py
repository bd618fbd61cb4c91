"""Tissue motions: the displacement of the tissue wall along its surface normal over time.

Every motion has ``position(t)`` (m, positive along the surface normal, i.e. toward the
catheter), ``velocity(t)`` (m/s) and ``frequency(t)`` (Hz: the instantaneous beat frequency,
the truth for frequency estimators; 0 for a still wall). All three take a scalar (→ float) or
an array of times (s, → array of the same shape).

A periodic motion is ``offset + amplitude · w(φ(t))``: a waveform ``w`` of one cycle, zero mean
and unit half peak-to-peak (so ``amplitude`` is half the peak-to-peak excursion), driven by a
rate profile whose phase ``φ(t) = ∫ f dt`` (cycles, φ(0) = 0) stays continuous when the rate
changes.

Motions and their parameters (SI; defaults in brackets):

=========================  ================================================================
motion                     parameters
=========================  ================================================================
``Fixed``                  ``offset`` [0] m
``Ramp``                   ``start``, ``end`` m, ``duration`` s, ``t0`` [0] s: constant-speed move, then
                           still (bringing the tissue to the catheter)
``Sinusoid``               ``amplitude`` m, ``freq_hz``, ``phase`` [0] rad, ``offset`` [0] m
``Cardiac``                ``amplitude`` [4.25e-3] m (8.5 mm peak-to-peak, atrial wall, thesis
                           §6.2), ``freq_hz`` [1.0], ``n_harmonics`` [8]: a ventricular-wall-like
                           trace (fast systolic excursion, rapid early filling, diastasis,
                           atrial kick), the first harmonics of :data:`CARDIAC_KEYPOINTS`
``RespirationHeartbeat``   ``heart_amplitude`` [2.5e-3] m, ``heart_hz`` [1.0], ``resp_amplitude``
                           [5e-3] m, ``resp_hz`` [0.25], ``rsa_depth_hz`` [0.05] (respiratory
                           sinus arrhythmia: heart rate rises during inspiration),
                           ``n_harmonics`` [8]; ``frequency`` is the heart's
``FrequencyStep``          ``f0``, ``f1`` Hz, ``t_step`` s, ``amplitude`` m, ``waveform``
                           [``"sine"`` | ``"cardiac"``]: the rate jumps from f0 to f1 at t_step;
                           ``beat_spread`` [0] (each beat's length varies by up to ±that share),
                           ``seed`` [0]
``HeartRateVariability``   ``amplitude`` m, ``mean_hz``, ``rsa_depth_hz`` [0.06] at ``rsa_freq_hz``
                           [0.25], ``lf_depth_hz`` [0.04] at ``lf_freq_hz`` [0.1] (Mayer waves),
                           ``seed`` [0] (phases of the two modulations), ``waveform`` [``"cardiac"``]
=========================  ================================================================

The thesis bench moved its tissue sinusoidally with 5 mm amplitude at 0.37 Hz and up to
0.65 Hz (§6.2-6.4; the catheter's pull wires could not follow faster); real hearts beat at
≈ 1-1.7 Hz. :func:`motion_from_spec` builds any of these from a dict (``{"kind": "sinusoid",
...}``), for configuration files and command lines.
"""
from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

ArrayLike = float | np.ndarray

CARDIAC_KEYPOINTS: tuple[tuple[float, float], ...] = (
    (0.00, 0.00),   # onset of systole (R wave), end-diastolic position
    (0.05, 0.05),   # isovolumic contraction
    (0.15, 0.45),
    (0.25, 0.85),   # ejection
    (0.33, 1.00),   # end systole: largest excursion
    (0.40, 0.90),   # isovolumic relaxation
    (0.50, 0.45),   # rapid early filling
    (0.60, 0.22),
    (0.75, 0.15),   # diastasis
    (0.85, 0.12),
    (0.92, 0.02),   # atrial kick
    (1.00, 0.00),
)
"""One cardiac cycle of wall excursion (phase in cycles from systole onset, relative excursion)."""

RESPIRATION_KEYPOINTS: tuple[tuple[float, float], ...] = (
    (0.00, 0.00), (0.20, 0.55), (0.40, 1.00),   # inspiration (~40 % of the cycle)
    (0.55, 0.70), (0.75, 0.15), (1.00, 0.00),   # exhalation, end-expiratory pause
)
"""One breath of diaphragm-driven displacement (phase in cycles, relative excursion)."""


# -- waveforms -----------------------------------------------------------------------------

class Waveform:
    """A periodic waveform ``w(θ) = Σ_k a_k sin(2πkθ + φ_k)``, θ in cycles, normalised to zero
    mean and unit half peak-to-peak."""

    def __init__(self, harmonics: Sequence[tuple[float, float]]) -> None:
        h = np.asarray(harmonics, dtype=float)
        if h.ndim != 2 or h.shape[1] != 2 or len(h) == 0 or not np.all(np.isfinite(h)):
            raise ValueError("harmonics must be a non-empty sequence of finite (amplitude, phase_rad) pairs")
        if np.all(h[:, 0] == 0):
            raise ValueError("harmonics must have at least one non-zero amplitude")
        self._k = np.arange(1, len(h) + 1, dtype=float)
        half_pp = 0.5 * (self._extreme(h, +1.0) - self._extreme(h, -1.0))
        self.amplitudes = h[:, 0] / half_pp
        self.phases = h[:, 1]

    @classmethod
    def from_keypoints(cls, keypoints: Sequence[tuple[float, float]], n_harmonics: int) -> "Waveform":
        """Smooth periodic curve through ``(θ, value)`` keypoints (θ from 0 to 1, equal end values),
        truncated to its first ``n_harmonics`` Fourier harmonics."""
        if not (isinstance(n_harmonics, (int, np.integer)) and 1 <= n_harmonics <= 64):
            raise ValueError(f"n_harmonics must be a whole number in 1..64, got {n_harmonics!r}")
        kp = np.asarray(keypoints, dtype=float)
        if kp.ndim != 2 or kp.shape[1] != 2 or len(kp) < 3 or kp[0, 0] != 0.0 or kp[-1, 0] != 1.0:
            raise ValueError("keypoints must be (θ, value) pairs from θ = 0 to θ = 1")
        if np.any(np.diff(kp[:, 0]) <= 0) or kp[0, 1] != kp[-1, 1]:
            raise ValueError("keypoints need increasing θ and equal first and last values")
        n = 1024
        samples = CubicSpline(kp[:, 0], kp[:, 1], bc_type="periodic")(np.arange(n) / n)
        c = np.fft.rfft(samples)[1:n_harmonics + 1] * (2.0 / n)
        # Re(c e^{i2πkθ}) = |c| cos(2πkθ + arg c) = |c| sin(2πkθ + arg c + π/2)
        return cls(list(zip(np.abs(c), np.angle(c) + 0.5 * math.pi)))

    @staticmethod
    def _series(theta: np.ndarray, a: np.ndarray, p: np.ndarray) -> np.ndarray:
        k = np.arange(1, len(a) + 1, dtype=float)
        return np.sin(2.0 * math.pi * np.multiply.outer(theta, k) + p) @ a

    @classmethod
    def _extreme(cls, h: np.ndarray, sign: float) -> float:
        """Largest (sign +1) or smallest (-1) value of the raw series: grid, then refined."""
        theta = np.linspace(0.0, 1.0, 4096, endpoint=False)
        i = int(np.argmax(sign * cls._series(theta, h[:, 0], h[:, 1])))
        step = 1.0 / 4096
        res = minimize_scalar(lambda th: -sign * float(cls._series(np.array([th]), h[:, 0], h[:, 1])[0]),
                              bounds=(theta[i] - step, theta[i] + step), method="bounded",
                              options={"xatol": 1e-12})
        return sign * -float(res.fun)

    def value(self, theta: np.ndarray) -> np.ndarray:
        """w(θ), θ in cycles."""
        arg = 2.0 * math.pi * np.multiply.outer(np.asarray(theta, dtype=float), self._k) + self.phases
        return np.sin(arg) @ self.amplitudes

    def slope(self, theta: np.ndarray) -> np.ndarray:
        """dw/dθ, per cycle."""
        arg = 2.0 * math.pi * np.multiply.outer(np.asarray(theta, dtype=float), self._k) + self.phases
        return np.cos(arg) @ (2.0 * math.pi * self._k * self.amplitudes)


SINE = Waveform([(1.0, 0.0)])


@functools.lru_cache(maxsize=16)
def cardiac_waveform(n_harmonics: int = 8) -> Waveform:
    """The ventricular-wall-like cycle of :data:`CARDIAC_KEYPOINTS`, ``n_harmonics`` harmonics."""
    return Waveform.from_keypoints(CARDIAC_KEYPOINTS, n_harmonics)


def _named_waveform(name: str, n_harmonics: int = 8) -> Waveform:
    if name == "sine":
        return SINE
    if name == "cardiac":
        return cardiac_waveform(n_harmonics)
    raise ValueError(f"waveform must be 'sine' or 'cardiac', got {name!r}")


# -- rate profiles -------------------------------------------------------------------------

class RateProfile(ABC):
    """Instantaneous frequency ``frequency(t)`` (Hz) and its integral ``cycles(t)`` (φ(0) = 0)."""

    @abstractmethod
    def frequency(self, t: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def cycles(self, t: np.ndarray) -> np.ndarray: ...


class ConstantRate(RateProfile):
    def __init__(self, freq_hz: float) -> None:
        self.freq_hz = _rate("freq_hz", freq_hz)

    def frequency(self, t: np.ndarray) -> np.ndarray:
        return np.full(np.shape(t), self.freq_hz)

    def cycles(self, t: np.ndarray) -> np.ndarray:
        return self.freq_hz * np.asarray(t, dtype=float)


class StepRate(RateProfile):
    """f0 before ``t_step``, f1 from then on; the phase is continuous across the step."""

    def __init__(self, f0: float, f1: float, t_step: float) -> None:
        self.f0 = _rate("f0", f0)
        self.f1 = _rate("f1", f1)
        self.t_step = _non_negative("t_step", t_step)

    def frequency(self, t: np.ndarray) -> np.ndarray:
        return np.where(np.asarray(t, dtype=float) < self.t_step, self.f0, self.f1)

    def cycles(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.where(t < self.t_step, self.f0 * t, self.f0 * self.t_step + self.f1 * (t - self.t_step))


class ModulatedRate(RateProfile):
    """``f(t) = mean + Σ_i depth_i sin(2π m_i t + ψ_i)``; the phase integral is analytic."""

    def __init__(self, mean_hz: float, terms: Sequence[tuple[float, float, float]]) -> None:
        self.mean_hz = _rate("mean_hz", mean_hz)
        self.terms = tuple((float(d), float(m), float(p)) for d, m, p in terms)
        for d, m, _ in self.terms:
            _non_negative("modulation depth (Hz)", d)
            _positive("modulation frequency (Hz)", m)
        if sum(d for d, _, _ in self.terms) >= self.mean_hz:
            raise ValueError("modulation depths must sum to less than the mean rate, or the rate would reach 0")

    def frequency(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        f = np.full(t.shape, self.mean_hz)
        for d, m, p in self.terms:
            f = f + d * np.sin(2.0 * math.pi * m * t + p)
        return f

    def cycles(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        c = self.mean_hz * t
        for d, m, p in self.terms:  # ∫0^t d sin(2πmτ + p) dτ
            c = c - d / (2.0 * math.pi * m) * (np.cos(2.0 * math.pi * m * t + p) - math.cos(p))
        return c


class BeatToBeatRate(RateProfile):
    """A base rate whose beats each last a random ``1 + ε_n`` of the base's cycles, ε_n uniform
    in ±``spread`` (beat-to-beat heart-rate variability): the phase is the base's cycle count
    warped piecewise linearly, so it stays continuous and beat n runs at f_base/(1 + ε_n)."""

    MAX_BEATS = 4096

    def __init__(self, base: RateProfile, spread: float, seed: int = 0) -> None:
        self.base = base
        self.spread = _non_negative("spread", spread)
        if self.spread >= 0.5:
            raise ValueError(f"spread must be below 0.5, got {spread!r}")
        if not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {seed!r}")
        self.seed = int(seed)
        eps = np.random.default_rng(self.seed).uniform(-self.spread, self.spread, self.MAX_BEATS)
        self._u = np.concatenate([[0.0], np.cumsum(1.0 + eps)])   # base cycles at each beat start
        self._n = np.arange(self._u.size, dtype=float)             # beats
        self._slope = 1.0 / (1.0 + eps)

    def cycles(self, t: np.ndarray) -> np.ndarray:
        u = self.base.cycles(t)
        return np.interp(u, self._u, self._n)

    def frequency(self, t: np.ndarray) -> np.ndarray:
        u = np.asarray(self.base.cycles(t), dtype=float)
        i = np.clip(np.searchsorted(self._u, u, side="right") - 1, 0, self._slope.size - 1)
        return self.base.frequency(t) * self._slope[i]


# -- motions -------------------------------------------------------------------------------

class Motion(ABC):
    """Tissue displacement along its surface normal; see the module docstring."""

    @abstractmethod
    def _position(self, t: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _velocity(self, t: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _frequency(self, t: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def to_spec(self) -> dict[str, Any]:
        """Parameters as a dict that :func:`motion_from_spec` turns back into this motion."""

    def position(self, t: ArrayLike) -> ArrayLike:
        """Displacement along the surface normal, m."""
        return _like(t, self._position(np.asarray(t, dtype=float)))

    def velocity(self, t: ArrayLike) -> ArrayLike:
        """d position / dt, m/s."""
        return _like(t, self._velocity(np.asarray(t, dtype=float)))

    def frequency(self, t: ArrayLike) -> ArrayLike:
        """Instantaneous beat frequency, Hz (0 when the wall does not move periodically)."""
        return _like(t, self._frequency(np.asarray(t, dtype=float)))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.to_spec().items() if k != 'kind')})"


class Fixed(Motion):
    """A still wall at ``offset`` (m) from its rest pose."""

    def __init__(self, offset: float = 0.0) -> None:
        self.offset = _finite("offset", offset)

    def _position(self, t: np.ndarray) -> np.ndarray:
        return np.full(t.shape, self.offset)

    def _velocity(self, t: np.ndarray) -> np.ndarray:
        return np.zeros(t.shape)

    def _frequency(self, t: np.ndarray) -> np.ndarray:
        return np.zeros(t.shape)

    def to_spec(self) -> dict[str, Any]:
        return {"kind": "fixed", "offset": self.offset}


class Ramp(Motion):
    """The wall moves at constant speed from ``start`` to ``end`` (m) over ``duration`` (s),
    starting at ``t0`` (s), and then stays: e.g. bringing the tissue up to the catheter."""

    def __init__(self, start: float, end: float, duration: float, t0: float = 0.0) -> None:
        self.start = _finite("start", start)
        self.end = _finite("end", end)
        self.duration = _positive("duration", duration)
        self.t0 = _non_negative("t0", t0)

    def _progress(self, t: np.ndarray) -> np.ndarray:
        return np.clip((t - self.t0) / self.duration, 0.0, 1.0)

    def _position(self, t: np.ndarray) -> np.ndarray:
        return self.start + (self.end - self.start) * self._progress(t)

    def _velocity(self, t: np.ndarray) -> np.ndarray:
        moving = (t >= self.t0) & (t < self.t0 + self.duration)
        return np.where(moving, (self.end - self.start) / self.duration, 0.0)

    def _frequency(self, t: np.ndarray) -> np.ndarray:
        return np.zeros(t.shape)

    def to_spec(self) -> dict[str, Any]:
        return {"kind": "ramp", "start": self.start, "end": self.end, "duration": self.duration, "t0": self.t0}


class PeriodicMotion(Motion):
    """``offset + amplitude · w(φ(t))`` for a waveform ``w`` and a rate profile."""

    def __init__(self, amplitude: float, waveform: Waveform, rate: RateProfile, offset: float = 0.0) -> None:
        self.amplitude = _non_negative("amplitude", amplitude)
        if self.amplitude > 0.05:
            raise ValueError(f"amplitude must be at most 0.05 m (a wall excursion), got {amplitude!r}")
        self.offset = _finite("offset", offset)
        self.waveform = waveform
        self.rate = rate

    def _position(self, t: np.ndarray) -> np.ndarray:
        return self.offset + self.amplitude * self.waveform.value(self.rate.cycles(t))

    def _velocity(self, t: np.ndarray) -> np.ndarray:
        return self.amplitude * self.waveform.slope(self.rate.cycles(t)) * self.rate.frequency(t)

    def _frequency(self, t: np.ndarray) -> np.ndarray:
        return self.rate.frequency(t)

    def to_spec(self) -> dict[str, Any]:
        raise NotImplementedError  # the named subclasses know their parameters


class Sinusoid(PeriodicMotion):
    """``offset + amplitude · sin(2π f t + phase)``."""

    def __init__(self, amplitude: float, freq_hz: float, phase: float = 0.0, offset: float = 0.0) -> None:
        self.phase = _finite("phase", phase)
        super().__init__(amplitude, Waveform([(1.0, self.phase)]), ConstantRate(freq_hz), offset)

    def to_spec(self) -> dict[str, Any]:
        return {"kind": "sinusoid", "amplitude": self.amplitude, "freq_hz": self.rate.freq_hz,  # type: ignore[attr-defined]
                "phase": self.phase, "offset": self.offset}


class Cardiac(PeriodicMotion):
    """A heartbeat-like wall trace at a constant rate (see :data:`CARDIAC_KEYPOINTS`)."""

    def __init__(self, amplitude: float = 4.25e-3, freq_hz: float = 1.0, n_harmonics: int = 8,
                 offset: float = 0.0) -> None:
        self.n_harmonics = n_harmonics
        super().__init__(amplitude, cardiac_waveform(n_harmonics), ConstantRate(freq_hz), offset)

    def to_spec(self) -> dict[str, Any]:
        return {"kind": "cardiac", "amplitude": self.amplitude, "freq_hz": self.rate.freq_hz,  # type: ignore[attr-defined]
                "n_harmonics": self.n_harmonics, "offset": self.offset}


class FrequencyStep(PeriodicMotion):
    """A periodic wall whose rate jumps from ``f0`` to ``f1`` (Hz) at ``t_step`` (s); with
    ``beat_spread`` > 0 each beat's length varies by up to that share (``BeatToBeatRate``)."""

    def __init__(self, f0: float, f1: float, t_step: float, amplitude: float, waveform: str = "sine",
                 offset: float = 0.0, beat_spread: float = 0.0, seed: int = 0) -> None:
        self.waveform_name = waveform
        self.step_rate = StepRate(f0, f1, t_step)
        self.beat_spread = _non_negative("beat_spread", beat_spread)
        self.seed = seed
        rate: RateProfile = (BeatToBeatRate(self.step_rate, beat_spread, seed) if beat_spread > 0
                             else self.step_rate)
        super().__init__(amplitude, _named_waveform(waveform), rate, offset)

    def to_spec(self) -> dict[str, Any]:
        r = self.step_rate
        return {"kind": "frequency_step", "f0": r.f0, "f1": r.f1, "t_step": r.t_step,
                "amplitude": self.amplitude, "waveform": self.waveform_name, "offset": self.offset,
                "beat_spread": self.beat_spread, "seed": self.seed}


class HeartRateVariability(PeriodicMotion):
    """A beating wall whose rate wanders: respiratory sinus arrhythmia (RSA, at the breathing
    rate) plus a slow low-frequency (Mayer-wave) modulation, both sinusoidal in rate."""

    def __init__(self, amplitude: float, mean_hz: float, rsa_depth_hz: float = 0.06, rsa_freq_hz: float = 0.25,
                 lf_depth_hz: float = 0.04, lf_freq_hz: float = 0.1, seed: int = 0, waveform: str = "cardiac",
                 offset: float = 0.0) -> None:
        if not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {seed!r}")
        self.seed = int(seed)
        self.waveform_name = waveform
        p_rsa, p_lf = np.random.default_rng(self.seed).uniform(0.0, 2.0 * math.pi, size=2)
        rate = ModulatedRate(mean_hz, [(rsa_depth_hz, rsa_freq_hz, p_rsa), (lf_depth_hz, lf_freq_hz, p_lf)])
        super().__init__(amplitude, _named_waveform(waveform), rate, offset)

    def to_spec(self) -> dict[str, Any]:
        r: ModulatedRate = self.rate  # type: ignore[assignment]
        (d1, m1, _), (d2, m2, _) = r.terms
        return {"kind": "hrv", "amplitude": self.amplitude, "mean_hz": r.mean_hz, "rsa_depth_hz": d1,
                "rsa_freq_hz": m1, "lf_depth_hz": d2, "lf_freq_hz": m2, "seed": self.seed,
                "waveform": self.waveform_name, "offset": self.offset}


class RespirationHeartbeat(Motion):
    """Slow breathing displacement plus a heartbeat whose rate follows the breath (RSA).

    ``frequency(t)`` is the heart's rate (the motion a compensator synchronises with);
    ``respiration_frequency(t)`` the breathing rate.
    """

    def __init__(self, heart_amplitude: float = 2.5e-3, heart_hz: float = 1.0, resp_amplitude: float = 5e-3,
                 resp_hz: float = 0.25, rsa_depth_hz: float = 0.05, n_harmonics: int = 8,
                 offset: float = 0.0) -> None:
        _rate("resp_hz", resp_hz)
        _rate("heart_hz", heart_hz)
        if resp_hz >= heart_hz:
            raise ValueError(f"resp_hz ({resp_hz}) must be below heart_hz ({heart_hz})")
        self.n_harmonics = n_harmonics
        # heart rate highest mid-inspiration: RSA in phase with the breath's fundamental rise
        self.heart = PeriodicMotion(heart_amplitude, cardiac_waveform(n_harmonics),
                                    ModulatedRate(heart_hz, [(rsa_depth_hz, resp_hz, 0.0)]))
        self.breath = PeriodicMotion(resp_amplitude, Waveform.from_keypoints(RESPIRATION_KEYPOINTS, 4),
                                     ConstantRate(resp_hz))
        self.offset = _finite("offset", offset)

    def _position(self, t: np.ndarray) -> np.ndarray:
        return self.offset + self.breath._position(t) + self.heart._position(t)

    def _velocity(self, t: np.ndarray) -> np.ndarray:
        return self.breath._velocity(t) + self.heart._velocity(t)

    def _frequency(self, t: np.ndarray) -> np.ndarray:
        return self.heart._frequency(t)

    def respiration_frequency(self, t: ArrayLike) -> ArrayLike:
        """Breathing rate, Hz."""
        return _like(t, self.breath._frequency(np.asarray(t, dtype=float)))

    def to_spec(self) -> dict[str, Any]:
        hr: ModulatedRate = self.heart.rate  # type: ignore[assignment]
        return {"kind": "respiration_heartbeat", "heart_amplitude": self.heart.amplitude, "heart_hz": hr.mean_hz,
                "resp_amplitude": self.breath.amplitude, "resp_hz": self.breath.rate.freq_hz,  # type: ignore[attr-defined]
                "rsa_depth_hz": hr.terms[0][0], "n_harmonics": self.n_harmonics, "offset": self.offset}


MOTIONS: dict[str, type[Motion]] = {
    "fixed": Fixed,
    "ramp": Ramp,
    "sinusoid": Sinusoid,
    "cardiac": Cardiac,
    "respiration_heartbeat": RespirationHeartbeat,
    "frequency_step": FrequencyStep,
    "hrv": HeartRateVariability,
}


def motion_from_spec(spec: Mapping[str, Any]) -> Motion:
    """Build a motion from ``{"kind": name, **parameters}`` (kinds: keys of :data:`MOTIONS`)."""
    if not isinstance(spec, Mapping) or "kind" not in spec:
        raise ValueError(f"motion spec must be a mapping with a 'kind' ({', '.join(MOTIONS)}), got {spec!r}")
    params = dict(spec)
    kind = params.pop("kind")
    if kind not in MOTIONS:
        raise ValueError(f"unknown motion kind {kind!r}; expected one of {', '.join(MOTIONS)}")
    try:
        return MOTIONS[kind](**params)
    except TypeError as exc:  # unknown or missing parameter names
        raise ValueError(f"bad parameters for motion {kind!r}: {exc}") from None


# -- helpers -------------------------------------------------------------------------------

def _like(t: ArrayLike, value: np.ndarray) -> ArrayLike:
    return float(value) if np.ndim(t) == 0 else value


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _positive(name: str, value: Any) -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


MAX_RATE_HZ = 5.0
"""Upper bound on any tissue rate (300 beats/min)."""


def _rate(name: str, value: Any) -> float:
    v = _positive(name, value)
    if v > MAX_RATE_HZ:
        raise ValueError(f"{name} must be at most {MAX_RATE_HZ} Hz, got {value!r}")
    return v


def _non_negative(name: str, value: Any) -> float:
    v = _finite(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


__all__ = [
    "BeatToBeatRate", "CARDIAC_KEYPOINTS", "Cardiac", "ConstantRate", "Fixed", "Ramp", "FrequencyStep", "HeartRateVariability", "MOTIONS",
    "ModulatedRate", "Motion", "PeriodicMotion", "RateProfile", "RespirationHeartbeat", "SINE", "Sinusoid",
    "StepRate", "Waveform", "cardiac_waveform", "motion_from_spec",
]
