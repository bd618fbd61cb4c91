"""Contact-force PID through the handle (thesis ch. 4, Fig. 4.8).

Incremental (velocity) form: each tick the handle base position moves by

    Δh = Kp·Δe + Ki·e·dt + Kd·Δė          (e = F_ref - F, N; h in m)

rate-limited to ``rate_max``. Anti-windup: the base is re-anchored every tick to the position
the safety envelope actually let through (``track_actual``), so limits on range, speed or
force never accumulate in the controller. The reference ramps toward the target at
``setpoint_rate`` (a step target becomes a ramp: no derivative kick, small overshoot).
Before contact the handle advances at ``approach_rate`` to seek the tissue. A feed-forward
offset (motion compensation) rides on top of the base: handle = base + offset.
"""
from __future__ import annotations

import math

from slave.config import ForceGains, Limits


class ForceController:
    """Stateful PID; ``step`` returns the desired handle position (m)."""

    def __init__(self, gains: ForceGains, limits: Limits) -> None:
        self.gains = gains
        self.limits = limits
        self.base: float | None = None
        self._offset = 0.0
        self._ref: float | None = None
        self._e_prev: float | None = None
        self._de_filt = 0.0
        self._de_prev = 0.0

    def reset(self, base: float | None) -> None:
        """Start afresh from handle position ``base`` (m) (bumpless)."""
        self.base = base
        self._offset = 0.0
        self._ref = None
        self._e_prev = None
        self._de_filt = 0.0
        self._de_prev = 0.0

    def track_actual(self, commanded: float) -> None:
        """Anti-windup: the handle position (m) the safety envelope let through this tick."""
        self.base = commanded - self._offset

    def step(self, target: float, force: float | None, contact: bool, dt: float,
             offset: float = 0.0, kp: float | None = None, ki: float | None = None) -> float:
        """Desired handle position (m) for force target ``target`` (N) given feedback ``force``
        (N; None = unknown → hold), contact flag, tick ``dt`` (s) and feed-forward ``offset`` (m)."""
        g = self.gains
        if self.base is None:
            raise ValueError("ForceController.step before reset(base)")
        self._offset = offset
        if force is None or not math.isfinite(force) or dt <= 0:
            return self.base + offset
        if not contact and force < 0.5 * target:
            # seek the tissue: no error integration while nothing pushes back
            self._ref = force
            self._e_prev = None
            self.base += g.approach_rate * dt
            return self.base + offset
        if self._ref is None:
            self._ref = force
        step = g.setpoint_rate * dt
        self._ref = min(max(target, self._ref - step), self._ref + step)
        e = self._ref - force
        if self._e_prev is None:
            self._e_prev = e
        de = e - self._e_prev
        # derivative on a first-order filtered error rate
        alpha = dt / (g.derivative_tau + dt) if g.derivative_tau > 0 else 1.0
        self._de_filt += alpha * (de / dt - self._de_filt)
        kp_ = g.kp if kp is None else kp
        ki_ = g.ki if ki is None else ki
        dh = kp_ * de + ki_ * e * dt + g.kd * (self._de_filt - self._de_prev)
        self._de_prev = self._de_filt
        self._e_prev = e
        lim = g.rate_max * dt
        dh = min(max(dh, -lim), lim)
        self.base += dh
        return self.base + offset
