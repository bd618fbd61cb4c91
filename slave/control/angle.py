"""Tip-angle control in free space with the delay-compensated trajectory (thesis §6.3.3).

The handle is set through the actuation inverse (inverse hysteresis map + creep
cancellation, ``slave.control.actuation``) of the modified trajectory of eq 6.1,

    Φ_m(t) = Φ_des(t + τ_d)                                     # eq 6.1

where τ_d = τ_d(f) is the delay at the trajectory's frequency of what the actuation inverse
leaves (the fast lag and dead time), and the excursion about the trajectory's centre is
divided by that residual's gain. The future
desired angle comes from a quasi-periodic Kalman predictor fed with the streamed targets
(the same model as the tissue motion); for a trajectory that is not periodic (a step, a
slow drift) the prediction is not trusted and Φ_m = Φ_des. A slow integral trim on the
camera's tip angle (compared with the target at the frame's exposure time) removes the
static map error.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from slave.config import AngleGains, Estimation, Limits
from slave.estimation.tissue import TissueMotionEstimator


class AngleController:
    """Feed-forward through the inverse map + eq 6.1 + integral trim."""

    predictor_interval = 0.01
    """Target samples fed to the periodic predictor at most this often, s."""

    def __init__(self, gains: AngleGains, limits: Limits, actuation: Any = None,
                 delay_model: Any = None) -> None:
        self.gains = gains
        self.limits = limits
        self.actuation = actuation
        """``ActuationInverse`` (None without a calibration)."""
        self.model = actuation.model if actuation is not None else None
        self.delay_model = delay_model
        self._history: deque[tuple[float, float]] = deque(maxlen=2000)
        self._predictor = self._new_predictor()
        self._last_fed: float | None = None
        self._trim = 0.0
        self._last_obs_angle: float | None = None
        self.last_modified: float | None = None
        """Φ_m of the last step, rad."""

    @staticmethod
    def _new_predictor() -> TissueMotionEstimator:
        # angles in rad instead of m: noise/walk settings scaled to a trajectory of ~10°
        est = Estimation(tissue_harmonics=2, tissue_meas_noise=math.radians(0.05),
                         tissue_amp_walk=math.radians(0.5), tissue_freq_walk_hz=0.02)
        pred = TissueMotionEstimator(est)
        pred.dc.min_hysteresis = math.radians(0.5)
        return pred

    def reset(self, base: float | None) -> None:
        self._history.clear()
        self._predictor = self._new_predictor()
        self._last_fed = None
        self._trim = 0.0
        self.last_modified = None

    def observe_target(self, angle: float, now: float) -> None:
        """A new target angle (rad) at time ``now`` (s)."""
        self._history.append((now, angle))
        if self._last_fed is None or now - self._last_fed >= self.predictor_interval:
            self._predictor.update(angle, now)
            self._last_fed = now

    def target_at(self, t: float) -> float | None:
        """Desired angle (rad) at past time ``t``, from the target history."""
        if not self._history:
            return None
        ts = np.fromiter((h[0] for h in self._history), float)
        vs = np.fromiter((h[1] for h in self._history), float)
        return float(np.interp(t, ts, vs))

    def _delay_and_gain(self, freq_hz: float) -> tuple[float, float]:
        residual = self.actuation.residual if self.actuation is not None else None
        if self.delay_model is not None:
            tau = float(self.delay_model.delay(freq_hz))
        else:
            tau = residual.delay(freq_hz) if residual is not None else 0.0
        gain = residual.gain(freq_hz) if residual is not None else 1.0
        return tau, max(gain, 0.2)

    def modified_target(self, now: float) -> tuple[float, float, float] | None:
        """(Φ_m(now) of eq 6.1, trajectory centre, amplitude gain) in rad, rad, 1; the centre
        is Φ_m and the gain 1 when the trajectory is not (yet) seen as periodic."""
        if not self._history:
            return None
        current = self._history[-1][1]
        if not self.gains.delay_compensation:
            return current, current, 1.0
        est = self._predictor.estimate(now)
        if est.confidence < 0.5 or not math.isfinite(est.frequency_hz):
            return current, current, 1.0
        tau, gain = self._delay_and_gain(est.frequency_hz)
        predicted = self._predictor.predict(now + tau)  # eq 6.1
        if not math.isfinite(predicted):
            return current, current, 1.0
        return predicted, est.mean, gain

    def step(self, now: float, dt: float, measured: tuple[float, float] | None,
             contact: bool) -> float:
        """Desired handle position (m). ``measured`` is (tip angle rad, frame stamp s) or None."""
        if self.actuation is None:
            raise ValueError("angle control needs a calibration")
        mod = self.modified_target(now)
        if mod is None:
            raise ValueError("angle control before any target")
        phi_m, centre, gain = mod
        g = self.gains
        if measured is not None and not contact and g.ki > 0:
            angle, stamp = measured
            if stamp != self._last_obs_angle:
                frame_dt = 1.0 / 30.0 if self._last_obs_angle is None else min(stamp - self._last_obs_angle, 0.2)
                self._last_obs_angle = stamp
                ref = self.target_at(stamp)
                # trim only the static map error: not while the tip is still on its way
                if ref is not None and math.isfinite(angle) and abs(ref - angle) < g.trim_window:
                    self._trim += g.ki * (ref - angle) * frame_dt
                    self._trim = min(max(self._trim, -g.trim_max), g.trim_max)
        cmd_angle = phi_m + self._trim
        self.last_modified = phi_m
        if not g.delay_compensation:
            # plain feed-forward through the static map (mid-branch), nothing dynamic undone
            return self.model.handle_for_angle(cmd_angle, 0)
        # the play branch follows the trajectory, not the slow trim (no trim-driven reversals)
        return self.actuation.handle_for(cmd_angle, centre + self._trim, gain, branch_angle=phi_m)
