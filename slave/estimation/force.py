"""Sensorless contact-force estimation from the tip pose (thesis ch. 3, 4 and 6).

For each camera frame: the handle history gives the *effective* handle at the frame's
exposure time (the identified lag/creep response, ``HandleResponse``); the calibrated
hysteresis map, followed as a play operator between its push and pull branches, turns it
into the angle the tip would have in free space (``phi_free``); the PRB model turns that
into the actuation moment; the measured tip angle departing from ``phi_free`` means
contact (ch. 4: detected below 1 gf), and PRB ``force_from_angle`` along the contact
direction gives the force magnitude.

The contact direction is the wall normal leaned by the tip-tissue friction: a sliding tip is
pushed along the edge of the Coulomb cone (atan μ off the normal, against the sliding), and a
sticking one keeps the friction it had. A play operator on the camera's tip position along
the wall (width ``friction_play``) gives that friction state s ∈ [−1, 1]; the force direction
is normal − atan(μ·s). Without it (μ = 0) the estimate is along the normal.

Contact detection has two channels. The angle channel: the departure, averaged over a few
frames, beyond ``contact_angle_threshold`` in the pushing sense. The position channel (when
the calibration gives the push-branch free tip curve): during a quasi-static push the wall
holds the tip back from where the free tip would be, by ~1 mm per gf along the normal — ten
times the camera's position noise, where the angle departure (~1° per gf) is about one noise
σ — so the tip's displacement off the free curve, beyond a free-space baseline that absorbs
the slowly varying error of the predicted free angle, flags contact below 1 gf. While it
listens its verdict stands, either way; otherwise the angle channel decides.

The handle response runs at loop rate (``advance``), the estimate at frame rate
(``update``); both are cheap (a few exponentials and one Newton solve per frame).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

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
    """Free-space tip angle expected from the handle history, rad."""
    measured_angle: float
    """Tip angle seen by the camera, rad."""
    departure: float
    """measured_angle - free_angle, rad."""
    contact: bool
    valid: bool
    reason: str = ""
    """Why the estimate is not valid (empty when it is)."""
    raw_force: float = 0.0
    """Signed model force before contact gating, N."""


class ForceEstimator:
    """Frame-by-frame force estimate with contact detection (hysteresis on the departure)."""

    def __init__(self, calibration: Any, config: Estimation | None = None) -> None:
        self.config = config or Estimation()
        self.model = calibration if isinstance(calibration, CatheterModel) else CatheterModel(calibration)
        self.response = self.model.response
        self._state: tuple[float, float] | None = None
        self._t: float | None = None
        self._eff: deque[tuple[float, float]] = deque(maxlen=1024)
        self._phi_free: float | None = None
        self._contact = False
        self._above = 0
        self._dep_filt: float | None = None
        self._init: list[float] = []
        self._slide_anchor: float | None = None
        self._slide_pos = 0.0
        self._pos = _PositionChannel()
        self.last: ForceEstimate | None = None

    @property
    def contact(self) -> bool:
        return self._contact

    @property
    def phi_free(self) -> float | None:
        """Current free-space angle of the play state, rad (None before the first frame)."""
        return self._phi_free

    def reset(self) -> None:
        self._state = None
        self._t = None
        self._eff.clear()
        self._phi_free = None
        self._contact = False
        self._above = 0
        self._dep_filt = None
        self._init = []
        self._slide_anchor = None
        self._pos = _PositionChannel()
        self.last = None

    def advance(self, t: float, handle: float) -> float:
        """Feed the measured handle (m) at time t (s); returns the effective handle (m)."""
        if self._state is None or self._t is None:
            self._state = self.response.initial(handle)
            d_eff = handle
        else:
            self._state, d_eff = self.response.step(self._state, handle, max(t - self._t, 0.0))
        self._t = t
        self._eff.append((t, d_eff))
        return d_eff

    def effective_handle(self, t: float) -> float | None:
        """Effective handle (m) at time t, interpolated; None before any handle sample."""
        if not self._eff:
            return None
        t = t - self.response.dead_time_s
        if t >= self._eff[-1][0]:
            return self._eff[-1][1]
        ts = np.fromiter((e[0] for e in self._eff), float, len(self._eff))
        vs = np.fromiter((e[1] for e in self._eff), float, len(self._eff))
        return float(np.interp(t, ts, vs))

    def friction_state(self, tip_x: float, tip_y: float) -> float:
        """Play-operator friction state s ∈ [−1, 1] after the tip reached (tip_x, tip_y) (m):
        +1 once the tip has slid ``friction_play`` along the wall tangent (the normal turned
        by +90°), −1 the other way, in between while it sticks. The position is averaged
        over a few frames first (``friction_smoothing``)."""
        n = self.config.contact_direction
        p = -math.sin(n) * tip_x + math.cos(n) * tip_y
        w = self.config.friction_play
        if self._slide_anchor is None:
            self._slide_anchor = self._slide_pos = p
        self._slide_pos = p = self._slide_pos + self.config.friction_smoothing * (p - self._slide_pos)
        self._slide_anchor = min(max(self._slide_anchor, p - w), p + w)
        return (p - self._slide_anchor) / w

    def force_direction(self, obs: TipObservation) -> float:
        """Direction (rad) of the tissue's force on the tip for this frame: the normal leaned
        along the friction cone by the sliding state."""
        cfg = self.config
        mu = self.model.wall_friction
        if not (mu > 0 and finite(float(obs.tip[0]), float(obs.tip[1]))):
            return cfg.contact_direction
        s = self.friction_state(float(obs.tip[0]), float(obs.tip[1]))
        return cfg.contact_direction - math.atan(mu * s)

    def _position_contact(self, obs: TipObservation, phi_free: float, phi_free_prev: float) -> bool | None:
        """Position channel: True while the tip sits beyond the free curve by more than the
        threshold; False while it listens (a quasi-static push, baseline taken in free space)
        and the tip is on its free curve; None when it has no say."""
        cfg = self.config
        ch = self._pos
        if self.model.free_tip_table is None or not finite(float(obs.tip[0]), float(obs.tip[1])):
            return None
        dt = obs.stamp - ch.stamp if ch.stamp is not None else 0.0
        ch.stamp = obs.stamp
        rate = (phi_free - phi_free_prev) / dt if dt > 0 else 0.0
        n = cfg.contact_direction
        # displacement along the contact direction off the free tip at phi_free (m)
        resid = (math.cos(n) * float(obs.tip[0]) + math.sin(n) * float(obs.tip[1])
                 - self.model.measured_free_position(phi_free, n))
        if 0.0 < rate < cfg.position_gate_rate:
            ch.run += 1
        else:
            ch.run = 0
        if ch.run < cfg.position_gate_frames:
            ch.restart()
            return None
        if ch.baseline is None:
            if self._contact:
                return None  # a baseline is a free-space one: not taken while pressing
            ch.baseline, ch.count = resid, 1
            return None
        rel = resid - ch.baseline
        thr = cfg.position_contact_threshold
        armed = ch.count >= cfg.position_warmup_frames
        if armed and rel > thr:
            ch.above += 1
            ch.contact = ch.contact or ch.above >= cfg.position_contact_frames
            return True if ch.contact else None
        ch.above = 0
        if rel < cfg.contact_release_ratio * thr:
            ch.contact = False
            # free space: the baseline follows the slow error of the free-angle prediction
            a = min(1.0, dt / cfg.position_baseline_s) if armed else 1.0 / (ch.count + 1)
            ch.baseline += a * (resid - ch.baseline)
            ch.count += 1
            return False if armed else None
        return True if ch.contact else None

    def update(self, obs: TipObservation) -> ForceEstimate:
        """Estimate for one camera observation (uses the handle history fed to ``advance``)."""
        cfg = self.config
        phi = float(obs.tip[2])
        dirn = self.force_direction(obs)
        handle = self.effective_handle(obs.stamp)
        if not finite(handle, phi):
            est = ForceEstimate(obs.stamp, 0.0, dirn, math.nan, phi, math.nan, self._contact, False,
                                "no handle position" if not finite(handle) else "non-finite tip angle")
            self.last = est
            return est
        if self._phi_free is None or len(self._init) < cfg.startup_frames:
            # start-up assumes free space (as when the force sensor is zeroed): the play state is
            # the observed angle, averaged over the first frames (camera noise), within the
            # branches at this handle; no contact decision until then
            self._init.append(phi)
            lo = min(self.model.free_angle(float(handle), 1), self.model.free_angle(float(handle), -1))
            hi = max(self.model.free_angle(float(handle), 1), self.model.free_angle(float(handle), -1))
            self._phi_free = min(max(sum(self._init) / len(self._init), lo), hi)
            est = ForceEstimate(obs.stamp, 0.0, dirn, self._phi_free, phi, phi - self._phi_free, False, True)
            self.last = est
            return est
        phi_free_prev = self._phi_free
        self._phi_free = phi_free = self.model.free_angle_play(float(handle), self._phi_free)
        departure = phi - phi_free
        pos_contact = self._position_contact(obs, phi_free, phi_free_prev)
        # contact decision on a short average of the departure (camera angle noise ~0.5°)
        a = cfg.contact_smoothing
        self._dep_filt = departure if self._dep_filt is None else self._dep_filt + a * (departure - self._dep_filt)
        raw = self.model.force(phi, phi_free, dirn, float(handle))
        pushing = math.isfinite(raw) and raw > 0
        if pos_contact is not None:
            # the position channel listens: its verdict stands (ten times the angle's SNR)
            self._above = 0
            self._contact = pos_contact
        elif abs(self._dep_filt) > cfg.contact_angle_threshold and pushing:
            self._above += 1
            if self._above >= cfg.contact_frames:
                self._contact = True
        else:
            self._above = 0
            if abs(self._dep_filt) < cfg.contact_release_ratio * cfg.contact_angle_threshold or not pushing:
                self._contact = False
        if not math.isfinite(raw):
            est = ForceEstimate(obs.stamp, 0.0, dirn, phi_free, phi, departure, self._contact, False,
                                "no stable PRB equilibrium explains the tip angle", raw)
        else:
            force = max(raw, 0.0) if self._contact else 0.0
            est = ForceEstimate(obs.stamp, force, dirn, phi_free, phi, departure, self._contact, True, "", raw)
        self.last = est
        return est


class _PositionChannel:
    """State of the position channel of contact detection (see the module docstring)."""

    def __init__(self) -> None:
        self.stamp: float | None = None
        self.run = 0
        self.restart()

    def restart(self) -> None:
        """Forget the baseline (the gate closed)."""
        self.baseline: float | None = None
        self.count = 0
        self.above = 0
        self.contact = False
