"""The calibrated catheter model as the slave uses it.

One adapter over ``shared.calibration.Calibration`` (PRB 3R parameters + the handle-to-angle
hysteresis map), so estimators and controllers ask the same questions in the same units:

* ``free_angle(handle, direction)`` — free-space tip angle (rad) for a handle displacement (m)
  while pushing (+1) or pulling (-1) the knob (eq 3.12 / 4.3 form, fitted);
* ``handle_for_angle(angle, direction)`` — the inverse map, clamped to the handle range;
* ``actuation_moment(phi_free)`` — PRB tip moment (N·m) that bends the free tip to phi_free;
* ``force(phi, phi_free, direction)`` — the sensorless force (N) of ch. 3/4/6;
* ``free_tip(handle, direction)`` — free-space tip pose [x, y, phi] for a handle position.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np


class CatheterModel:
    """Calibrated PRB 3R + handle map (SI units)."""

    def __init__(self, calibration: Any) -> None:
        prb = getattr(calibration, "prb", None)
        hmap = getattr(calibration, "handle_map", None)
        if prb is None or hmap is None:
            raise ValueError("calibration: needs a PRB model ('prb') and a handle map ('handle_map')")
        self.calibration = calibration
        self.prb = prb
        self.handle_map = hmap

    def free_angle(self, handle: float, direction: int = 0) -> float:
        """Free-space tip angle (rad) at handle displacement ``handle`` (m)."""
        return float(self.handle_map.angle(handle, direction))

    def handle_for_angle(self, angle: float, direction: int = 0) -> float:
        """Handle displacement (m) whose free-space tip angle is ``angle`` (rad)."""
        return float(self.handle_map.inverse(angle, direction))

    def actuation_moment(self, phi_free: float) -> float:
        """Tip moment (N·m) that bends the unloaded tip to ``phi_free`` (rad)."""
        return float(self.prb.actuation_moment(phi_free))

    def force(self, phi: float, phi_free: float, direction: float) -> float:
        """|F| (N) along ``direction`` (rad) that turns the tip bent to ``phi_free`` into ``phi``."""
        mz = self.actuation_moment(phi_free)
        return float(self.prb.force_from_angle(phi, mz, direction))

    def free_tip(self, handle: float, direction: int = 0) -> np.ndarray:
        """Free-space tip pose [x (m), y (m), phi (rad)] at handle displacement ``handle`` (m)."""
        mz = self.actuation_moment(self.free_angle(handle, direction))
        return np.asarray(self.prb.forward(0.0, 0.0, mz), dtype=float)

    def tip_velocity_per_handle(self, handle: float, direction: int = 0, step: float = 2e-4) -> np.ndarray:
        """d[x, y]/d(handle) of the free tip (dimensionless), central difference over ``step`` m."""
        lo = max(handle - step, 0.0)
        hi = handle + step
        a = self.free_tip(lo, direction)[:2]
        b = self.free_tip(hi, direction)[:2]
        return (b - a) / (hi - lo)


def finite(*values: float | None) -> bool:
    """True when every value is a finite number."""
    return all(v is not None and math.isfinite(v) for v in values)
