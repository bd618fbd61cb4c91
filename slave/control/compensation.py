"""Motion compensation: eq 6.2 generalised.

The thesis drives the handle with a sinusoid in phase with the tissue, advanced by the
handle→tip delay: d_m(t) = d_org(t + τ_d) (eq 6.2). Here d_org is the *predicted tissue
motion mapped through the inverse static map*, so the free-space tip moves along the
tissue's motion axis n by as much as the tissue does (the contact deformation — and so the
force — then stays put), and the delay comes from the identified handle response at the
estimated frequency:

    s⁺   = ŝ(t + τ_d(f))                         Kalman prediction over the delay (eq 6.2)
    φ_ff = P_n⁻¹(P_n(φ_base) + g·(s⁺ − s̄))      free angle moving the free tip by s⁺ − s̄ along n
    Δφ   = (φ_ff − φ_base) / |G_r(f)|             amplitude lost in the residual lag

with P_n(φ) = n·p_free(φ) from the PRB model, φ_base the force loop's free-angle base,
g ``Compensation.feedforward_gain`` and τ_d, G_r the phase delay and gain of what the
actuation inverse leaves of the handle→tip response (fast lag + dead time: the play and the
creep it undoes itself). The force PID trims on top (φ*_cmd = φ_base + Δφ).
"""
from __future__ import annotations

import math
from typing import Any

from slave.config import Compensation
from slave.estimation.model import CatheterModel
from slave.estimation.tissue import TissueEstimate, TissueMotionEstimator


class MotionCompensator:
    """Feed-forward free-angle offset (rad) from the predicted tissue motion."""

    def __init__(self, config: Compensation, model: CatheterModel | None, residual: Any,
                 contact_direction: float, delay_model: Any = None) -> None:
        self.config = config
        self.model = model
        self.residual = residual
        """What is left of the handle→tip response after the actuation inverse (HandleResponse)."""
        self.delay_model = delay_model
        """Optional measured τ_d(f) table (``DelayModel``) to use instead of the residual's phase delay."""
        self.axis = contact_direction
        """Tissue motion axis (rad): its positive direction is the wall normal, toward the catheter."""
        self.last_offset = 0.0
        self.last_delay = 0.0
        self.last_gain = 1.0

    def reset(self) -> None:
        self.last_offset = 0.0

    def delay_and_gain(self, freq_hz: float) -> tuple[float, float]:
        """τ_d(f) (s) and the residual amplitude ratio at f."""
        gain = self.residual.gain(freq_hz) if self.residual is not None else 1.0
        if self.delay_model is not None:
            return float(self.delay_model.delay(freq_hz)), gain
        return (self.residual.delay(freq_hz) if self.residual is not None else 0.0), gain

    def feedforward(self, tissue: TissueEstimate | None, now: float, phi_base: float,
                    predictor: TissueMotionEstimator | None = None) -> float:
        """Free-angle offset (rad) to add to the force loop's base φ* at time ``now``."""
        m = self.model
        if (m is None or tissue is None or predictor is None or not math.isfinite(tissue.frequency_hz)
                or tissue.confidence < self.config.min_confidence):
            self.last_offset = 0.0
            return 0.0
        tau, gain = self.delay_and_gain(tissue.frequency_hz)
        self.last_delay, self.last_gain = tau, gain
        ahead = predictor.predict(now + tau)  # eq 6.2: d_m(t) = d_org(t + τ_d)
        if not math.isfinite(ahead):
            self.last_offset = 0.0
            return 0.0
        shift = self.config.feedforward_gain * (ahead - tissue.mean)
        phi_ff = m.angle_for_normal_shift(phi_base, shift, self.axis)
        offset = (phi_ff - phi_base) / max(gain, 0.2)
        self.last_offset = offset
        return offset
