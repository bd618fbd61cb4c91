"""Tissue-motion estimation: a quasi-periodic Kalman filter whose frequency is a state, next to
the thesis' direction-change frequency estimator (§6.4.3).

Motion model (Fourier series with a drifting phase, one filterpy ``ExtendedKalmanFilter``):

    state x = [c, θ, ω, a1, a2, b2, ..., aK, bK]
    z = c + a1·cos θ + Σ_{k≥2} (a_k·cos kθ + b_k·sin kθ)      (measurement h(x))
    θ' = θ + ω·dt; c, ω, a, b random walks                      (F, Q)

The first harmonic's sine coefficient is fixed at zero so θ is the motion's phase (θ = 0 at
the first-harmonic peak) and the state has no redundant rotation. The direction-change
estimator times successive peaks (and troughs) of the tracked position, with an amplitude
hysteresis against noise; each new cycle period is fed to the filter as a second, linear
measurement of ω, which keeps the filter locked after a frequency jump (ch. 6: resynchronised
within one or two cycles).

An EKF whose ω has gone far from the motion's rate (a slow breathing component caught while
the first harmonic's amplitude was still unknown, a large jump) can be too sure of itself for
the periods to pull it back: each moves ω by a share of the gap that shrinks with the filter's
variance. So periods far from ω are not fused but counted; ``tissue_relock_periods`` of them
in a row that agree with one another re-start the filter at their rate, with the phase of the
last peak and the last peak-to-trough excursion (a re-lock). ``predict(t)`` gives the tissue
position at a future time — over the actuation delay for the motion compensator.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from slave.config import Estimation

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class TissueEstimate:
    """Published tissue-motion state (SI units)."""

    stamp: float
    """Time the estimate refers to, s."""
    position: float
    """Filtered tissue position along its motion axis, m."""
    mean: float
    """Mean position (Fourier offset c), m."""
    frequency_hz: float
    """Kalman frequency estimate, Hz."""
    phase: float
    """Phase θ of the first harmonic in [0, 2π), rad (0 at its peak)."""
    amplitude: float
    """First-harmonic amplitude |a1|, m."""
    frequency_dc_hz: float | None
    """Direction-change (§6.4.3) frequency estimate, Hz (None before two like extrema)."""
    confidence: float
    """0..1: how far to trust the model for prediction."""


def _harmonic(x: np.ndarray, k: int) -> tuple[float, float]:
    """(cosine, sine) coefficients (m) of harmonic ``k`` ≥ 1 in state ``x`` (the first's sine
    is 0 by construction)."""
    if k == 1:
        return float(x[3]), 0.0
    return float(x[4 + 2 * (k - 2)]), float(x[5 + 2 * (k - 2)])


def _position(x: np.ndarray, theta: float, K: int) -> float:
    """The model's tissue position (m) at phase ``theta`` for state ``x`` with ``K`` harmonics."""
    z = float(x[0])
    for k in range(1, K + 1):
        a, b = _harmonic(x, k)
        z += a * math.cos(k * theta) + b * math.sin(k * theta)
    return z


@dataclass(frozen=True)
class TissuePredictor:
    """The filter as of its last update, read-only: what the loop reads from a filter another
    thread or process updates (``TissueMotionEstimator.snapshot``). A few numbers, so it is
    cheap to copy and to send."""

    x: np.ndarray
    """The state [c, θ, ω, a1, a2, b2, ...] at ``t``."""
    var_omega: float
    """Variance of ω, (rad/s)²."""
    t: float | None
    """Time of the state, s (None before the first measurement)."""
    K: int
    cycles: int
    """Cycles the direction-change estimator has timed."""
    frequency_dc_hz: float | None

    def predict(self, t: float) -> float:
        """Tissue position (m) predicted at time ``t`` (no covariance update)."""
        if self.t is None:
            return math.nan
        x = self.x
        return _position(x, float(x[1]) + float(x[2]) * (t - self.t), self.K)

    def predict_periodic(self, t: float, advance: Callable[[float], float],
                         gain: Callable[[float], float] | None = None, min_gain: float = 0.2,
                         harmonics: int | None = None) -> float:
        """The periodic part of the motion (m, mean left out) at time ``t`` with each harmonic
        k taken ``advance(k·f)`` (s) ahead and divided by ``gain(k·f)`` (floored at
        ``min_gain``): what a command must carry now so that, through a response of that delay
        and amplitude ratio at each harmonic, the motion it makes matches the tissue's; the
        first ``harmonics`` only (None: all the model's). NaN before the first measurement."""
        if self.t is None:
            return math.nan
        w = float(self.x[2])
        f = w / TWO_PI
        theta = float(self.x[1]) + w * (t - self.t)
        z = 0.0
        for k in range(1, min(self.K, harmonics or self.K) + 1):
            a, b = _harmonic(self.x, k)
            th = k * (theta + w * float(advance(k * f)))
            part = a * math.cos(th) + b * math.sin(th)
            z += part / max(float(gain(k * f)), min_gain) if gain is not None else part
        return z

    def periodic_rate(self, gain: Callable[[float], float] | None = None, min_gain: float = 0.2,
                      harmonics: int | None = None) -> float:
        """Bound on the speed (m/s) of ``predict_periodic``'s motion: Σ_k k·ω·|c_k| / gain(k·f)
        (floored at ``min_gain``) over its first ``harmonics``, with |c_k| each harmonic's
        amplitude; NaN before the first measurement."""
        if self.t is None:
            return math.nan
        w = float(self.x[2])
        rate = 0.0
        for k in range(1, min(self.K, harmonics or self.K) + 1):
            g = max(float(gain(k * w / TWO_PI)), min_gain) if gain is not None else 1.0
            rate += k * abs(w) * math.hypot(*_harmonic(self.x, k)) / g
        return rate

    def estimate(self, t: float) -> TissueEstimate:
        """The published estimate, propagated (without updating) to time ``t``."""
        if self.t is None:
            return TissueEstimate(t, math.nan, math.nan, math.nan, math.nan, math.nan, None, 0.0)
        x = self.x
        theta = float(x[1]) + float(x[2]) * (t - self.t)
        f = float(x[2]) / TWO_PI
        rel = math.sqrt(max(self.var_omega, 0.0)) / max(float(x[2]), 1e-6)
        conf = 0.0
        if self.cycles >= 1:
            conf = max(0.0, min(1.0, 1.0 - rel / 0.25))
            if self.frequency_dc_hz is not None and abs(self.frequency_dc_hz - f) > 0.15 * f:
                conf *= 0.5
        return TissueEstimate(stamp=t, position=_position(x, theta, self.K), mean=float(x[0]),
                              frequency_hz=f, phase=theta % TWO_PI, amplitude=abs(float(x[3])),
                              frequency_dc_hz=self.frequency_dc_hz, confidence=conf)


class DirectionChangeEstimator:
    """Frequency from the times at which the motion changes direction (§6.4.3).

    A peak is declared when the position has fallen ``hysteresis`` below its running maximum
    (a trough symmetrically); the period is the time between two peaks (or two troughs), so
    asymmetric waveforms do not bias it. ``hysteresis`` adapts to a share of the recent
    peak-to-peak amplitude.
    """

    def __init__(self, min_hysteresis: float = 0.3e-3, share: float = 0.2) -> None:
        self.min_hysteresis = min_hysteresis
        self.share = share
        self._ext_val: float | None = None
        self._ext_t: float | None = None
        self._seeking_peak = True
        self._peaks: deque[tuple[float, float]] = deque(maxlen=4)
        self._troughs: deque[tuple[float, float]] = deque(maxlen=4)
        self.periods: deque[float] = deque(maxlen=8)
        """The latest full periods (peak to peak, trough to trough), oldest first, s."""
        self.frequency_hz: float | None = None
        self.half_period: float | None = None
        """Twice the time between the last peak and trough, s (None until both were seen)."""
        self._n_extrema = 0
        self._recent: deque[tuple[float, float]] = deque(maxlen=240)
        self.cycles = 0

    def _hyst(self) -> float:
        if self._peaks and self._troughs:
            p2p = self._peaks[-1][1] - self._troughs[-1][1]
            return max(self.min_hysteresis, self.share * abs(p2p))
        return self.min_hysteresis

    def update(self, z: float, t: float) -> float | None:
        """Feed one position sample (m) at time t (s); returns a new period (s) when a cycle
        just completed, else None."""
        self._recent.append((t, z))
        if self._ext_val is None:
            self._ext_val, self._ext_t = z, t
            return None
        h = self._hyst()
        new_period = None
        if self._seeking_peak:
            if z >= self._ext_val:
                self._ext_val, self._ext_t = z, t
            elif self._ext_val - z > h:
                new_period = self._record(self._peaks, self._vertex(self._ext_val, h, +1), self._ext_val)
                self._seeking_peak = False
                self._ext_val, self._ext_t = z, t
        else:
            if z <= self._ext_val:
                self._ext_val, self._ext_t = z, t
            elif z - self._ext_val > h:
                new_period = self._record(self._troughs, self._vertex(self._ext_val, h, -1), self._ext_val)
                self._seeking_peak = True
                self._ext_val, self._ext_t = z, t
        return new_period

    def _vertex(self, ext: float, h: float, sign: int) -> float:
        """Time of the extremum refined by a parabola through the samples within h of it
        (sample timing alone would quantise the period to the frame interval)."""
        pts = []
        for t, z in reversed(list(self._recent)[:-1]):  # the contiguous run around the extremum
            if sign * (z - ext) >= -h:
                pts.append((t, z))
            elif t < self._ext_t:
                break
        if len(pts) < 5:
            return self._ext_t
        ts = np.array([p[0] for p in pts])
        zs = np.array([p[1] for p in pts])
        t0 = float(self._ext_t)
        a, b, _ = np.polyfit(ts - t0, zs, 2)
        if sign * a >= 0:
            return t0
        tv = t0 - b / (2 * a)
        return float(tv) if ts.min() <= tv <= ts.max() else t0

    @property
    def extrema(self) -> int:
        """Peaks and troughs seen so far."""
        return self._n_extrema

    @property
    def last_peak(self) -> tuple[float, float] | None:
        """(time s, position m) of the latest peak, None before one."""
        return self._peaks[-1] if self._peaks else None

    @property
    def last_trough(self) -> tuple[float, float] | None:
        """(time s, position m) of the latest trough, None before one."""
        return self._troughs[-1] if self._troughs else None

    def _record(self, store: deque, t: float, v: float) -> float | None:
        self._n_extrema += 1
        store.append((t, v))
        other = self._troughs if store is self._peaks else self._peaks
        # half period: from the last extremum of the other kind (faster, biased for asymmetric waves)
        self.half_period = 2.0 * (t - other[-1][0]) if other and t > other[-1][0] else None
        if len(store) < 2:
            return None
        period = store[-1][0] - store[-2][0]
        if period <= 0:
            return None
        self.frequency_hz = 1.0 / period
        self.cycles += 1
        self.periods.append(period)
        return period


class TissueMotionEstimator:
    """EKF on the quasi-periodic model + direction-change frequency measurements."""

    def __init__(self, config: Estimation | None = None) -> None:
        self.config = cfg = config or Estimation()
        self.K = max(1, int(cfg.tissue_harmonics))
        self.n = 3 + 1 + 2 * (self.K - 1)
        self.dc = DirectionChangeEstimator()
        self.ekf = ExtendedKalmanFilter(dim_x=self.n, dim_z=1)
        self._t: float | None = None
        self._initialised = False
        self._updates = 0
        self._far = 0
        self.relocks = 0
        """Times the filter was re-started from the direction-change periods."""

    # -- model pieces (pure in the state) -----------------------------------------------
    def hx(self, x: np.ndarray) -> np.ndarray:
        """Measurement h(x): tissue position, m."""
        return np.array([self._position(x, float(x[1]))])

    def _position(self, x: np.ndarray, theta: float) -> float:
        return _position(x, theta, self.K)

    def HJacobian(self, x: np.ndarray) -> np.ndarray:
        theta = float(x[1])
        H = np.zeros((1, self.n))
        H[0, 0] = 1.0
        dth = -float(x[3]) * math.sin(theta)
        H[0, 3] = math.cos(theta)
        for k in range(2, self.K + 1):
            ia, ib = 4 + 2 * (k - 2), 5 + 2 * (k - 2)
            a, b = float(x[ia]), float(x[ib])
            H[0, ia] = math.cos(k * theta)
            H[0, ib] = math.sin(k * theta)
            dth += k * (-a * math.sin(k * theta) + b * math.cos(k * theta))
        H[0, 1] = dth
        return H

    def _FQ(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        F = np.eye(self.n)
        F[1, 2] = dt  # θ' = θ + ω dt
        q_w = (TWO_PI * cfg.tissue_freq_walk_hz) ** 2 * dt
        q_a = cfg.tissue_amp_walk ** 2 * dt
        Q = np.zeros((self.n, self.n))
        Q[0, 0] = q_a
        # ω random walk integrates into θ
        Q[1, 1] = q_w * dt * dt / 3.0 + 1e-6 * dt
        Q[1, 2] = Q[2, 1] = q_w * dt / 2.0
        Q[2, 2] = q_w
        Q[3, 3] = q_a
        for i in range(4, self.n):
            Q[i, i] = cfg.tissue_harmonic_walk ** 2 * dt
        return F, Q

    # -- API ------------------------------------------------------------------------------
    def _init(self, z: float, t: float) -> None:
        cfg = self.config
        x = np.zeros(self.n)
        x[0] = z
        x[2] = TWO_PI * cfg.tissue_freq_init_hz
        self.ekf.x = x
        P = np.eye(self.n) * (2e-3) ** 2
        P[0, 0] = (3e-3) ** 2
        P[1, 1] = math.pi ** 2
        P[2, 2] = (TWO_PI * 0.3) ** 2
        self.ekf.P = P
        self.ekf.R = np.array([[cfg.tissue_meas_noise ** 2]])
        self._t = t
        self._initialised = True

    def update(self, z: float, t: float) -> TissueEstimate:
        """Fuse one tissue-position measurement ``z`` (m) taken at time ``t`` (s)."""
        if not math.isfinite(z) or not math.isfinite(t):
            raise ValueError("tissue measurement: z and t must be finite")
        if not self._initialised:
            self._init(z, t)
        elif t > self._t:
            self._propagate(t)
        else:
            return self.estimate(t)
        self.ekf.update(np.array([z]), self.HJacobian, self.hx)
        n_before = self.dc.extrema
        period = self.dc.update(z, t)
        if self.dc.extrema > n_before and self.dc.half_period:
            self._fuse_frequency(1.0 / self.dc.half_period, self.config.tissue_half_period_sd)
        if period is not None:
            self._period(period, t)
        self._clamp()
        self._updates += 1
        return self.estimate(t)

    def _propagate(self, t: float) -> None:
        dt = t - self._t
        F, Q = self._FQ(dt)
        self.ekf.F = F
        self.ekf.Q = Q
        self.ekf.predict()
        self._t = t

    def _period(self, period: float, t: float) -> None:
        """Fuse a new full period, or count it as far from ω and re-lock on enough of them."""
        cfg = self.config
        f_kf = float(self.ekf.x[2]) / TWO_PI
        if abs(1.0 / period - f_kf) <= cfg.tissue_relock_share * f_kf:
            self._far = 0
            self._fuse_frequency(1.0 / period, cfg.tissue_period_sd)
            return
        self._far += 1
        n = max(1, int(cfg.tissue_relock_periods))
        rates = [1.0 / p for p in list(self.dc.periods)[-n:]]
        if self._far < n or len(rates) < n:
            return
        f = float(np.mean(rates))
        if (max(rates) - min(rates)) < cfg.tissue_relock_agree * f and cfg.tissue_freq_min_hz <= f <= cfg.tissue_freq_max_hz:
            self._relock(f, t)

    def _relock(self, f_hz: float, t: float) -> None:
        """Re-start the filter at rate ``f_hz`` (Hz), phased on the last peak (θ = 0 there) and
        sized on the last peak and trough; the harmonics above the first start again at zero."""
        peak, trough = self.dc.last_peak, self.dc.last_trough
        if peak is None or trough is None:
            return
        w = TWO_PI * f_hz
        x = np.zeros(self.n)
        x[0] = 0.5 * (peak[1] + trough[1])
        x[1] = math.fmod(w * (t - peak[0]), TWO_PI)
        x[2] = w
        x[3] = 0.5 * abs(peak[1] - trough[1])
        P = np.eye(self.n) * (2e-3) ** 2
        P[0, 0] = P[3, 3] = (1e-3) ** 2
        P[1, 1] = 0.5 ** 2  # a cardiac wave's peak is not its first harmonic's
        P[2, 2] = (w * self.config.tissue_period_sd) ** 2
        self.ekf.x, self.ekf.P = x, P
        self._far = 0
        self.relocks += 1

    def _fuse_frequency(self, f_hz: float, rel_sd: float) -> None:
        """Linear measurement of ω from the direction-change estimator (σ = rel_sd·ω)."""
        cfg = self.config
        if not cfg.tissue_freq_min_hz <= f_hz <= cfg.tissue_freq_max_hz:
            return
        H = np.zeros((1, self.n))
        H[0, 2] = 1.0
        R = np.array([[(TWO_PI * rel_sd * f_hz) ** 2]])
        x, P = self.ekf.x, self.ekf.P
        y = TWO_PI * f_hz - float(x[2])
        S = H @ P @ H.T + R
        K = P @ H.T / S
        self.ekf.x = x + (K * y).ravel()
        I_KH = np.eye(self.n) - K @ H
        self.ekf.P = I_KH @ P @ I_KH.T + K @ R @ K.T

    def _clamp(self) -> None:
        cfg = self.config
        x = self.ekf.x
        w_lo, w_hi = TWO_PI * cfg.tissue_freq_min_hz, TWO_PI * cfg.tissue_freq_max_hz
        x[2] = min(max(float(x[2]), w_lo), w_hi)
        if x[3] < 0:  # keep a1 ≥ 0: shift the phase by π instead
            x[3] = -x[3]
            x[1] += math.pi
            for k in range(2, self.K + 1):
                if k % 2:
                    x[4 + 2 * (k - 2)] *= -1
                    x[5 + 2 * (k - 2)] *= -1
        x[1] = math.fmod(float(x[1]), TWO_PI)
        self.ekf.x = x

    def snapshot(self) -> TissuePredictor:
        """The filter's state now, read-only (a copy: later updates do not change it)."""
        if not self._initialised:
            return TissuePredictor(np.zeros(self.n), 0.0, None, self.K, self.dc.cycles, self.dc.frequency_hz)
        return TissuePredictor(np.array(self.ekf.x, dtype=float), float(self.ekf.P[2, 2]), self._t, self.K,
                               self.dc.cycles, self.dc.frequency_hz)

    def predict(self, t: float) -> float:
        """Tissue position (m) predicted at time ``t`` from the latest state (no covariance update)."""
        return self.snapshot().predict(t)

    def predict_periodic(self, t: float, advance: Callable[[float], float],
                         gain: Callable[[float], float] | None = None, min_gain: float = 0.2,
                         harmonics: int | None = None) -> float:
        """``TissuePredictor.predict_periodic`` on the latest state."""
        return self.snapshot().predict_periodic(t, advance, gain, min_gain, harmonics)

    def periodic_rate(self, gain: Callable[[float], float] | None = None, min_gain: float = 0.2,
                      harmonics: int | None = None) -> float:
        """``TissuePredictor.periodic_rate`` on the latest state."""
        return self.snapshot().periodic_rate(gain, min_gain, harmonics)

    def estimate(self, t: float) -> TissueEstimate:
        """The published estimate, propagated (without updating) to time ``t``."""
        return self.snapshot().estimate(t)
