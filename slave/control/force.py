"""Contact-force PID through the handle (thesis ch. 4, Fig. 4.8), in free-angle space.

The controller's output is the free-space tip angle φ* the handle should produce (the
actuation inverse, ``slave.control.actuation``, turns it into a knob position across the
play and the creep); the contact force follows φ* almost statically, which keeps the loop
simple. Incremental (velocity) form, each tick

    Δφ* = Kp·Δe + Ki·e·dt + Kd·Δė          (e = F_ref − F in N, φ* in rad)

rate-limited to ``rate_max``. Anti-windup: when the safety envelope (range, speed) did not
let the command through, the tick's increment is taken back (``reject_last``); when the soft
force limit backs the handle off, the base is re-anchored to what was actually commanded
(``back_calculate``). The reference ramps toward the target at ``setpoint_rate`` (no kick,
small overshoot). Before contact φ* rises at ``approach_rate`` to seek the tissue. A
feed-forward offset (motion compensation, rad) rides on top: φ*_cmd = base + offset.
"""
from __future__ import annotations

import math

import numpy as np

from slave.config import Compensation, ForceGains


class ForceController:
    """Stateful PID; ``step`` returns the commanded free angle φ* (rad)."""

    def __init__(self, gains: ForceGains, angle_range: tuple[float, float] = (-0.2, 2.6)) -> None:
        self.gains = gains
        self.angle_range = angle_range
        self.base: float | None = None
        self._last_dphi = 0.0
        self._ref: float | None = None
        self._e_prev: float | None = None
        self._de_filt = 0.0
        self._de_prev = 0.0
        self.seeking = True

    def reset(self, phi_base: float | None) -> None:
        """Start afresh from free angle ``phi_base`` (rad) (bumpless)."""
        self.base = phi_base
        self._last_dphi = 0.0
        self._ref = None
        self._e_prev = None
        self._de_filt = 0.0
        self._de_prev = 0.0
        self.seeking = True

    def reject_last(self) -> None:
        """Anti-windup: the last increment did not reach the handle; take it back."""
        if self.base is not None:
            self.base -= self._last_dphi
        self._last_dphi = 0.0

    def back_calculate(self, phi_actual: float) -> None:
        """Anti-windup against the force back-off: re-anchor the base (rad) below what was commanded."""
        if self.base is not None and phi_actual < self.base:
            self.base = phi_actual
        self._last_dphi = 0.0

    def step(self, target: float, force: float | None, contact: bool, dt: float, offset: float = 0.0,
             kp: float | None = None, ki: float | None = None) -> float:
        """φ*_cmd (rad) for force target ``target`` (N) given feedback ``force`` (N; None →
        hold), contact flag, tick ``dt`` (s) and feed-forward ``offset`` (rad)."""
        g = self.gains
        if self.base is None:
            raise ValueError("ForceController.step before reset(phi_base)")
        self._last_dphi = 0.0
        if force is None or not math.isfinite(force) or dt <= 0:
            return self.base + offset
        if self.seeking and not contact and force < 0.5 * target:
            # seek the tissue: no error integration while nothing pushes back
            self._ref = force
            self._e_prev = None
            dphi = g.approach_rate * dt
        else:
            self.seeking = False
            if self._ref is None:
                self._ref = max(force, 0.0)
            step = g.setpoint_rate * dt
            self._ref = min(max(target, self._ref - step), self._ref + step)
            e = self._ref - force
            if self._e_prev is None:
                self._e_prev = e
            de = e - self._e_prev
            alpha = dt / (g.derivative_tau + dt) if g.derivative_tau > 0 else 1.0
            self._de_filt += alpha * (de / dt - self._de_filt)
            kp_ = g.kp if kp is None else kp
            ki_ = g.ki if ki is None else ki
            dphi = kp_ * de + ki_ * e * dt + g.kd * (self._de_filt - self._de_prev)
            self._de_prev = self._de_filt
            self._e_prev = e
            lim = g.rate_max * dt
            dphi = min(max(dphi, -lim), lim)
        lo, hi = self.angle_range
        new = min(max(self.base + dphi, lo), hi)
        self._last_dphi = new - self.base
        self.base = new
        return self.base + offset


def scheduled_gains(kp: float, ki: float, freq_hz: float, schedule: Compensation) -> tuple[float, float]:
    """The force PID's (kp rad/N, ki rad/(N·s)) while compensating a tissue beating at
    ``freq_hz``: ``kp`` and ``ki`` times the schedule's factors at that rate
    (``Compensation.gain_schedule_hz``, ``kp_schedule``, ``ki_schedule``: linear in between,
    held beyond the ends); unchanged without a schedule or a finite rate."""
    hz = schedule.gain_schedule_hz
    if not hz or not math.isfinite(freq_hz):
        return kp, ki
    return (kp * float(np.interp(freq_hz, hz, schedule.kp_schedule)),
            ki * float(np.interp(freq_hz, hz, schedule.ki_schedule)))
