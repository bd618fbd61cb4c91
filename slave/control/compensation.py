"""Motion compensation: eq 6.2 generalised.

The thesis moves the handle with a sinusoid in phase with the tissue, advanced by the
handle→tip delay, d_m(t) = d_org(t + τ_d) (eq 6.2). Here d_org is the *predicted tissue
motion mapped through the inverse static map*: the handle displacement that moves the
free-space tip along the tissue's motion axis by as much as the tissue moves,

    Δd(t) = g · (ŝ(t + τ_d(f)) - ŝ_mean) / (n · ∂p_tip/∂d)

with ŝ the Kalman tissue prediction, f its estimated frequency, n the motion axis and
∂p_tip/∂d the free tip's velocity per handle displacement from the calibrated model at the
force loop's operating point. The force PID keeps trimming on top (handle = base + Δd).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from slave.config import Compensation
from slave.control.delay import DelayModel
from slave.estimation.model import CatheterModel
from slave.estimation.tissue import TissueEstimate, TissueMotionEstimator


class MotionCompensator:
    """Feed-forward handle offset (m) from the predicted tissue motion."""

    def __init__(self, config: Compensation, calibration: Any, delay_model: DelayModel | None,
                 contact_direction: float) -> None:
        self.config = config
        self.model = (calibration if isinstance(calibration, CatheterModel)
                      else CatheterModel(calibration) if calibration is not None else None)
        self.delay_model = delay_model
        # the tissue moves along the wall normal; its positive direction points into the
        # wall, i.e. opposite to the force the wall puts on the tip
        self.axis = np.array([-math.cos(contact_direction), -math.sin(contact_direction)])
        self._gain_cache: tuple[float, float] | None = None
        self.estimator: TissueMotionEstimator | None = None
        self.last_offset = 0.0

    def reset(self) -> None:
        self.last_offset = 0.0

    def handle_per_tissue(self, base: float) -> float:
        """Handle displacement per metre of tissue motion at handle position ``base`` (m/m)."""
        if self.model is None:
            return 0.0
        if self._gain_cache is not None and abs(self._gain_cache[0] - base) < 0.25e-3:
            return self._gain_cache[1]
        v = self.model.tip_velocity_per_handle(base)
        along = float(self.axis @ v)
        gain = 1.0 / along if abs(along) > 0.05 else 0.0
        gain = max(min(gain, 20.0), -20.0)
        self._gain_cache = (base, gain)
        return gain

    def feedforward(self, tissue: TissueEstimate | None, now: float, base: float,
                    predictor: TissueMotionEstimator | None = None) -> float:
        """Handle offset (m) to add to the force loop's base position at time ``now``."""
        if (tissue is None or predictor is None or not math.isfinite(tissue.frequency_hz)
                or tissue.confidence < self.config.min_confidence or self.delay_model is None):
            self.last_offset = 0.0
            return 0.0
        tau = self.delay_model.delay(tissue.frequency_hz)
        ahead = predictor.predict(now + tau)  # eq 6.2: d_m(t) = d_org(t + τ_d)
        if not math.isfinite(ahead):
            self.last_offset = 0.0
            return 0.0
        offset = self.config.feedforward_gain * self.handle_per_tissue(base) * (ahead - tissue.mean)
        self.last_offset = offset
        return offset
