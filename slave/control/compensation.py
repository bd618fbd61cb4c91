"""Motion compensation: eq 6.2 generalised.

The thesis drives the handle with a sinusoid in phase with the tissue, advanced by the
handle→tip delay: d_m(t) = d_org(t + τ_d) (eq 6.2). Here d_org is the *predicted tissue
motion mapped through the inverse static map*, so the free-space tip moves along the
tissue's motion axis n by as much as the tissue does (the contact deformation — and so the
force — then stays put), and the delay comes from the identified handle response at the
estimated frequency:

    s⁺   = ŝ(t + τ_d(f))                         Kalman prediction over the delay (eq 6.2)
    φ_ff = P_n⁻¹(P_n(φ_base) + g·(s⁺ − s̄))      free angle moving the free tip by s⁺ − s̄ along n
    w_ff = map⁻¹(φ_ff, direction of motion)      hysteresis (play) branch of the motion
    Δd   = (w_ff − map⁻¹(φ_base)) / |G(f)|        amplitude lost in the lag/creep response

with P_n(φ) = n·p_free(φ) from the PRB model, φ_base the free angle at the force loop's
operating handle and g ``Compensation.feedforward_gain``. The force PID trims on top
(handle = base + Δd).
"""
from __future__ import annotations

import math
from typing import Any

from slave.config import Compensation
from slave.estimation.model import CatheterModel
from slave.estimation.tissue import TissueEstimate, TissueMotionEstimator


class MotionCompensator:
    """Feed-forward handle offset (m) from the predicted tissue motion."""

    def __init__(self, config: Compensation, calibration: Any, delay_model: Any,
                 contact_direction: float) -> None:
        self.config = config
        self.model = (calibration if isinstance(calibration, CatheterModel)
                      else CatheterModel(calibration) if calibration is not None else None)
        self.delay_model = delay_model
        """Optional τ_d(f) table (``DelayModel``); the handle response's phase delay otherwise."""
        self.axis = contact_direction
        """Tissue motion axis (rad): its positive direction is the wall normal, toward the catheter."""
        self._phi_prev: float | None = None
        self._direction = 0
        self.last_offset = 0.0
        self.last_delay = 0.0

    def reset(self) -> None:
        self._phi_prev = None
        self._direction = 0
        self.last_offset = 0.0

    def delay(self, freq_hz: float) -> float:
        """τ_d(f), s."""
        if self.delay_model is not None:
            return float(self.delay_model.delay(freq_hz))
        if self.model is None:
            return 0.0
        return self.model.response.delay(freq_hz)

    def feedforward(self, tissue: TissueEstimate | None, now: float, base: float,
                    predictor: TissueMotionEstimator | None = None) -> float:
        """Handle offset (m) to add to the force loop's base position at time ``now``."""
        m = self.model
        if (m is None or tissue is None or predictor is None or not math.isfinite(tissue.frequency_hz)
                or tissue.confidence < self.config.min_confidence):
            self.last_offset = 0.0
            return 0.0
        f = tissue.frequency_hz
        tau = self.delay(f)
        self.last_delay = tau
        ahead = predictor.predict(now + tau)  # eq 6.2: d_m(t) = d_org(t + τ_d)
        if not math.isfinite(ahead):
            self.last_offset = 0.0
            return 0.0
        shift = self.config.feedforward_gain * (ahead - tissue.mean)
        phi_base = m.free_angle(base, 0)
        phi_ff = m.angle_for_normal_shift(phi_base, shift, self.axis)
        if self._phi_prev is not None and abs(phi_ff - self._phi_prev) > 1e-5:
            self._direction = 1 if phi_ff > self._phi_prev else -1
        self._phi_prev = phi_ff
        w_ff = m.handle_for_angle(phi_ff, self._direction)
        w_base = m.handle_for_angle(phi_base, 0)
        gain = max(m.response.gain(f), 0.2)
        offset = (w_ff - w_base) / gain
        self.last_offset = offset
        return offset
