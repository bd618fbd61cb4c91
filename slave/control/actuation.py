"""Inverse of the actuation chain: a desired free-space tip angle φ* → the handle command.

The controllers work in the free-space angle (what the pull wire actually sets; the contact
force follows from it), and this module turns φ* into a knob position through the
calibrated model, undoing what it can of the chain handle → lag/creep → play → map:

1. map⁻¹ on the branch of the motion (push or pull): the play (backlash) is crossed at once
   on a reversal instead of leaving the tip still while the knob travels through it; the
   branch switches only after φ* has reversed by ``reversal_deg`` (no chatter on noise);
2. creep: the slow share β of the response is cancelled by commanding
   d = (w* − β·ẑ)/(1 − β), with ẑ the creep state of the response model driven by the
   measured handle, so the effective drive follows w* through the fast lag alone.

What is left — the fast lag and dead time — is ``residual``, a HandleResponse without creep:
its phase delay τ_d(f) and gain are what eqs 6.1/6.2 compensate by looking ahead.
"""
from __future__ import annotations

import math
from dataclasses import replace

from slave.estimation.model import CatheterModel
from slave.estimation.response import HandleResponse


class ActuationInverse:
    """Stateful φ* → handle (m)."""

    def __init__(self, model: CatheterModel, reversal_deg: float = 1.0, creep_cancel: bool = True) -> None:
        self.model = model
        self.response = model.response
        self.residual: HandleResponse = replace(self.response, creep_frac=0.0, fit_rmse=None)
        self.reversal = math.radians(reversal_deg)
        self.creep_cancel = creep_cancel and self.response.creep_frac > 0
        self._state: tuple[float, float] | None = None
        self._t: float | None = None
        self._direction = 0
        self._extreme: float | None = None

    def reset(self, phi_now: float | None = None, direction: int = 1) -> None:
        """Restart the branch logic at angle ``phi_now`` (rad) moving ``direction`` (+1: the
        push branch, the one that bends further; the response state is kept: it follows the
        real handle)."""
        self._direction = direction
        self._extreme = phi_now

    @property
    def fast_gain(self) -> float:
        """Handle excursion per unit of effective-drive excursion for motion much faster than the
        creep: 1/(1 − β) when the creep is cancelled (only the fast share 1 − β of the knob's
        motion reaches the drive at once), else 1."""
        return 1.0 / (1.0 - self.response.creep_frac) if self.creep_cancel else 1.0

    def observe_handle(self, t: float, handle: float) -> None:
        """Drive the internal response model with the measured handle (m) at time t (s)."""
        if self._state is None or self._t is None:
            self._state = self.response.initial(handle)
        else:
            self._state, _ = self.response.step(self._state, handle, max(t - self._t, 0.0))
        self._t = t

    @property
    def direction(self) -> int:
        return self._direction

    def _update_direction(self, phi: float) -> None:
        """Branch of the motion: switches after φ* has come back ``reversal`` from its extreme."""
        if self._extreme is None:
            self._extreme = phi
            return
        if self._direction == 0:
            if abs(phi - self._extreme) > self.reversal:
                self._direction = 1 if phi > self._extreme else -1
                self._extreme = phi
        elif self._direction > 0:
            if phi >= self._extreme:
                self._extreme = phi
            elif self._extreme - phi > self.reversal:
                self._direction, self._extreme = -1, phi
        else:
            if phi <= self._extreme:
                self._extreme = phi
            elif phi - self._extreme > self.reversal:
                self._direction, self._extreme = 1, phi

    def drive_for(self, phi_star: float, branch_angle: float | None = None) -> float:
        """Effective drive w* (m) giving φ* on the current branch; the branch follows the
        motion of ``branch_angle`` (default φ* itself)."""
        self._update_direction(phi_star if branch_angle is None else branch_angle)
        return self.model.handle_for_angle(phi_star, self._direction)

    def handle_for(self, phi_star: float, centre: float | None = None, gain: float = 1.0,
                   branch_angle: float | None = None) -> float:
        """Handle (m) for φ* (rad). With ``centre`` (rad) and ``gain`` < 1, the drive's
        excursion about the centre's drive is divided by ``gain`` (amplitude the residual lag
        loses at the trajectory's frequency). ``branch_angle`` (rad): the signal whose
        reversals switch the play branch (e.g. the trajectory without a slow trim)."""
        w = self.drive_for(phi_star, branch_angle)
        if centre is not None and gain < 1.0:
            w_c = self.model.handle_for_angle(centre, self._direction)
            w = w_c + (w - w_c) / max(gain, 0.2)
        if not self.creep_cancel or self._state is None:
            return w
        beta = self.response.creep_frac
        z = self._state[1]
        return (w - beta * z) / (1.0 - beta)
