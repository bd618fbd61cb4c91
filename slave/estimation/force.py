"""Sensorless contact-force estimation from the tip pose (thesis ch. 3, 4 and 6).

For each camera frame: the handle position at the frame's exposure gives, through the
calibrated hysteresis map, the angle the tip would have in free space (``phi_free``); the
PRB model turns that into the actuation moment; the measured tip angle departing from
``phi_free`` means contact (ch. 4: detected below 1 gf), and PRB ``force_from_angle``
along the contact direction gives the force magnitude.

The tip follows the handle with a lag (ch. 6: a delay that depends on frequency), so the
free-space reference is the map's angle passed through the calibrated first-order lag and
dead time of the handle→tip response; with the handle still, this is the static map.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from slave.config import Estimation
from slave.devices import TipObservation
from slave.estimation.model import CatheterModel, finite


@dataclass(frozen=True)
class ForceEstimate:
    """Outcome for one camera frame (SI units)."""

    stamp: float
    """Frame exposure time, s."""
    force: float
    """Contact-force magnitude, N (0 when not in contact)."""
    direction: float
    """Direction of the force on the tip, rad (base frame)."""
    free_angle: float
    """Free-space tip angle expected from the handle, rad."""
    measured_angle: float
    """Tip angle seen by the camera, rad."""
    departure: float
    """measured_angle - free_angle, rad."""
    contact: bool
    valid: bool
    reason: str = ""
    """Why the estimate is not valid (empty when it is)."""


class ForceEstimator:
    """Frame-by-frame force estimate with contact detection (hysteresis on the departure)."""

    def __init__(self, calibration: Any, config: Estimation | None = None) -> None:
        self.config = config or Estimation()
        self.model = calibration if isinstance(calibration, CatheterModel) else CatheterModel(calibration)
        lag = self.config.free_angle_lag
        dead = self.config.free_angle_dead_time
        response = getattr(calibration, "response", None) or {}
        self.lag = lag if lag >= 0 else float(response.get("lag_s", 0.0))
        self.dead_time = dead if dead >= 0 else float(response.get("dead_time_s", 0.0))
        self._phi_free: float | None = None
        self._stamp: float | None = None
        self._contact = False
        self._above = 0

    @property
    def contact(self) -> bool:
        return self._contact

    def reset(self) -> None:
        self._phi_free = None
        self._stamp = None
        self._contact = False
        self._above = 0

    def free_angle(self, handle: float, direction: int, stamp: float) -> float:
        """Lagged free-space reference angle (rad) at ``stamp`` for the handle then (m)."""
        static = self.model.free_angle(handle, direction)
        if self._phi_free is None or self._stamp is None or self.lag <= 0:
            self._phi_free = static
        else:
            dt = max(stamp - self._stamp, 0.0)
            alpha = 1.0 - math.exp(-dt / self.lag)
            self._phi_free += alpha * (static - self._phi_free)
        self._stamp = stamp
        return self._phi_free

    def update(self, obs: TipObservation, handle: float | None, direction: int = 0) -> ForceEstimate:
        """Estimate for one observation; ``handle`` (m) is the knob position at ``obs.stamp
        - dead_time`` (the caller interpolates its history), ``direction`` +1 push / -1 pull."""
        cfg = self.config
        phi = float(obs.tip[2])
        dirn = cfg.contact_direction
        if not finite(handle, phi):
            return ForceEstimate(obs.stamp, 0.0, dirn, math.nan, phi, math.nan, self._contact, False,
                                 "no handle position" if not finite(handle) else "non-finite tip angle")
        phi_free = self.free_angle(float(handle), direction, obs.stamp)
        departure = phi - phi_free
        mag = abs(departure)
        if mag > cfg.contact_angle_threshold:
            self._above += 1
            if self._above >= cfg.contact_frames:
                self._contact = True
        else:
            self._above = 0
            if mag < cfg.contact_release_ratio * cfg.contact_angle_threshold:
                self._contact = False
        if not self._contact:
            return ForceEstimate(obs.stamp, 0.0, dirn, phi_free, phi, departure, False, True)
        try:
            force = self.model.force(phi, phi_free, dirn)
        except (ValueError, ArithmeticError) as exc:
            return ForceEstimate(obs.stamp, 0.0, dirn, phi_free, phi, departure, True, False,
                                 f"force_from_angle failed: {exc}")
        if not math.isfinite(force) or force < 0:
            return ForceEstimate(obs.stamp, 0.0, dirn, phi_free, phi, departure, True, False,
                                 f"force_from_angle gave {force!r}")
        return ForceEstimate(obs.stamp, force, dirn, phi_free, phi, departure, True, True)
