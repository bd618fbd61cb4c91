"""Sensorless contact-force estimation from the tip pose (thesis ch. 3, 4 and 6).

For each camera frame: the handle history gives the *effective* handle at the frame's
exposure time (the identified lag/creep response, ``HandleResponse``); the calibrated
hysteresis map, followed as a play operator between its push and pull branches, turns it
into the angle the wire drives the tip to, which the tip follows with a lag of its own: the
angle it would have in free space (``phi_free``); the PRB model turns that
into the actuation moment (its free configuration shifted by the wire's viscous drag at the
rate ``phi_free`` changes, when the calibration has it: ``prb.drag``); the measured tip
angle departing from ``phi_free`` means contact (ch. 4: detected below 1 gf), and PRB
``force_from_angle`` along the contact direction gives the force magnitude.

The contact direction is the wall normal leaned by the tip-tissue friction: a sliding tip is
pushed along the edge of the Coulomb cone (atan μ off the normal, against the sliding), and a
sticking one keeps the friction it had. A play operator on the camera's tip position along
the wall, Kalman-filtered (``slave.estimation.friction.WallSlide``), gives that friction state
s ∈ [−1, 1]; the force direction is normal − atan(μ·s). Without it (μ = 0) the estimate is
along the normal.

Contact detection has two channels. The angle channel: the departure, averaged over a few
frames, beyond a threshold in the pushing sense: ``contact_angle_threshold`` plus an allowance
for the free-angle prediction's error, which grows with the knob's recent motion (after fast
sweeps the lag/creep model leaves degrees of error for a while; no false contact then). The position channel (when
the calibration gives the push-branch free tip curve): during a quasi-static push the wall
holds the tip back from where the free tip would be, by ~1 mm per gf along the normal — ten
times the camera's position noise, where the angle departure (~1° per gf) is about one noise
σ — so the tip's displacement off the free curve, beyond a free-space baseline that absorbs
the slowly varying error of the predicted free angle, flags contact below 1 gf. While it
listens its verdict stands, either way; otherwise the angle channel decides. An angle-only
observation (the optical strain sensor's: no tip position, but an angle noise far below the
camera's) gets the same baseline logic on the angle held back from the free angle
(``strain_contact_threshold``), the thesis' §4.5.1 detection from the strain sensor's trend.

With ``Estimation.pose_fusion`` the force in contact is the angle method's fused with a
second estimate along the same direction from the tip *position* (``pose_force``: the PRB
about the predicted free shape), by their correlated uncertainties; off by default (on the
rendered-frame bench it made the estimate worse: see the setting's docstring).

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
from slave.estimation import pose_force
from slave.estimation.friction import WallSlide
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
    sigma: float = math.nan
    """Standard deviation of ``force``, N: the tip angle's and the predicted free angle's
    uncertainties through the model's sensitivity dF/dφ, or the fusion's σ with the pose
    estimate (NaN when not valid)."""
    angle_sigma: float = math.nan
    """σ of the angle method's force alone, N."""
    pose_force: float = math.nan
    """The tip-position estimate along ``direction`` (``slave.estimation.pose_force``), N (NaN
    when not computed: ``Estimation.pose_fusion`` off or no contact; or not valid)."""
    pose_sigma: float = math.nan
    """Its σ, N."""
    pose_weight: float = 0.0
    """Weight of the pose estimate in ``force`` (0: the angle method alone)."""
    pose_reason: str = ""
    """Why the pose estimate was not used (empty when it was or was not computed)."""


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
        self._tip_free = math.nan
        self._tip_stamp: float | None = None
        self._contact = False
        self._above = 0
        self._dep_filt: float | None = None
        self._init: list[float] = []
        self._slide = WallSlide(self.config.tip_position_sigma, self.config.slide_accel_sigma,
                                self.config.friction_play_sigmas, self.config.friction_stick_range)
        self._pos = _PositionChannel()
        self._strain_ch = _PositionChannel()
        self._motion = 0.0
        self._motion_at: tuple[float, float] | None = None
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
        self._tip_free = math.nan
        self._tip_stamp = None
        self._contact = False
        self._above = 0
        self._dep_filt = None
        self._init = []
        self._slide.reset()
        self._pos = _PositionChannel()
        self._strain_ch = _PositionChannel()
        self._motion = 0.0
        self._motion_at = None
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
        eff = np.array(list(self._eff))  # one C-level copy: ``advance`` may append from another thread
        if t >= eff[-1, 0]:
            return float(eff[-1, 1])
        return float(np.interp(t, eff[:, 0], eff[:, 1]))

    def friction_state(self, stamp: float, tip_x: float, tip_y: float) -> float:
        """Friction state s ∈ [−1, 1] after the tip reached (tip_x, tip_y) (m) at ``stamp`` (s):
        +1 while it slides along the wall tangent (the normal turned by +90°), −1 the other
        way, in between while it sticks (``WallSlide``)."""
        n = self.config.contact_direction
        return self._slide.update(stamp, -math.sin(n) * tip_x + math.cos(n) * tip_y)

    def force_direction(self, obs: TipObservation) -> float:
        """Direction (rad) of the tissue's force on the tip for this frame: the normal leaned
        along the friction cone by the sliding state."""
        cfg = self.config
        mu = self.model.wall_friction
        if not mu > 0:
            return cfg.contact_direction
        if finite(float(obs.tip[0]), float(obs.tip[1])):
            s = self.friction_state(obs.stamp, float(obs.tip[0]), float(obs.tip[1]))
        elif self._phi_free is not None:
            # no tip position (the strain sensor gives only the angle): the free tip's motion
            # along the wall stands in for the way the pressed tip is driven to slide
            s = self._slide.update(obs.stamp, self.model.normal_position(self._phi_free,
                                                                        cfg.contact_direction + 0.5 * math.pi))
        else:
            return cfg.contact_direction
        return cfg.contact_direction - math.atan(mu * s)

    def _tip_free_angle(self, stamp: float, map_prev: float, map_now: float) -> float:
        """The free tip's angle (rad) at ``stamp`` (s): the map's output (the play state) going
        from ``map_prev`` to ``map_now`` since the last frame, through the tip's own lag
        (``HandleResponse.tip_step``)."""
        dt = stamp - self._tip_stamp if self._tip_stamp is not None else 0.0
        self._tip_free = self.response.tip_step(self._tip_free, map_prev, map_now, max(dt, 0.0))
        self._tip_stamp = stamp if self._tip_stamp is None else max(stamp, self._tip_stamp)
        return self._tip_free

    def _angle_threshold(self, stamp: float, handle: float) -> float:
        """The angle channel's threshold (rad): ``contact_angle_threshold`` plus allowances for
        the error of the predicted free angle, which grows with the knob's motion (lag, creep
        and play are modelled, not exactly): one in proportion to the rate at which the knob
        drives the free angle (the knob's speed times the steeper branch's slope of the map:
        inside the play the predicted angle stands still while the real tip may not), a
        timing error of ``contact_rate_allowance`` s; and one to that drive's recent travel
        (after fast sweeps the prediction stays off by degrees for a while; leaky over
        ``contact_motion_time``)."""
        cfg = self.config
        prev = self._motion_at
        self._motion_at = (stamp, handle)
        if prev is None or stamp <= prev[0]:
            return cfg.contact_angle_threshold + cfg.contact_motion_allowance * self._motion
        dt = stamp - prev[0]
        dh = 1e-4
        slope = max(abs(self.model.free_angle(handle + dh, b) - self.model.free_angle(handle - dh, b)) / (2 * dh)
                    for b in (1, -1))
        step = slope * abs(handle - prev[1])
        decay = math.exp(-dt / cfg.contact_motion_time) if cfg.contact_motion_time > 0 else 0.0
        self._motion = self._motion * decay + step
        return (cfg.contact_angle_threshold + cfg.contact_rate_allowance * step / dt
                + cfg.contact_motion_allowance * self._motion)

    def _position_contact(self, obs: TipObservation, phi_free: float, phi_free_prev: float) -> bool | None:
        """Position channel: True while the tip sits beyond the free curve by more than the
        threshold; False while it listens (a quasi-static push, baseline taken in free space)
        and the tip is on its free curve; None when it has no say."""
        cfg = self.config
        if self.model.free_tip_table is None or not finite(float(obs.tip[0]), float(obs.tip[1])):
            return None
        n = cfg.contact_direction
        # displacement along the contact direction off the free tip at phi_free (m)
        resid = (math.cos(n) * float(obs.tip[0]) + math.sin(n) * float(obs.tip[1])
                 - self.model.measured_free_position(phi_free, n))
        return self._baseline_contact(self._pos, obs.stamp, resid, phi_free, phi_free_prev,
                                      cfg.position_contact_threshold)

    def _strain_contact(self, obs: TipObservation, phi_free: float, phi_free_prev: float) -> bool | None:
        """Angle channel with a free-space baseline, for an angle-only observation (the strain
        sensor's, whose noise is a small fraction of the camera's): the tip angle held back
        from the free angle, beyond its baseline, by more than ``strain_contact_threshold``
        during a quasi-static push (thesis §4.5.1: the change in the voltage trend at touch)."""
        if finite(float(obs.tip[0]), float(obs.tip[1])):
            return None
        return self._baseline_contact(self._strain_ch, obs.stamp, phi_free - float(obs.tip[2]), phi_free,
                                      phi_free_prev, self.config.strain_contact_threshold)

    def _baseline_contact(self, ch: "_PositionChannel", stamp: float, resid: float, phi_free: float,
                          phi_free_prev: float, thr: float) -> bool | None:
        """A residual that grows with the contact force, against a baseline taken in free
        space while the knob pushes slowly: True beyond ``thr``, False back near the baseline
        (the baseline then follows the slow error of the predicted free angle), None when the
        channel does not listen."""
        cfg = self.config
        dt = stamp - ch.stamp if ch.stamp is not None else 0.0
        ch.stamp = stamp
        rate = (phi_free - phi_free_prev) / dt if dt > 0 else 0.0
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

    def update(self, obs: TipObservation, angle_sigma: float | None = None) -> ForceEstimate:
        """Estimate for one observation (uses the handle history fed to ``advance``);
        ``angle_sigma``: σ of its tip angle, rad (default ``camera_angle_sigma``)."""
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
            self._phi_free = self._tip_free = min(max(sum(self._init) / len(self._init), lo), hi)
            self._tip_stamp = obs.stamp
            est = ForceEstimate(obs.stamp, 0.0, dirn, self._phi_free, phi, phi - self._phi_free, False, True)
            self.last = est
            return est
        map_prev = self._phi_free
        self._phi_free = self.model.free_angle_play(float(handle), self._phi_free)
        stamp_prev = self._tip_stamp
        phi_free_prev, phi_free = self._tip_free, self._tip_free_angle(obs.stamp, map_prev, self._phi_free)
        rate = free_rate(phi_free_prev, phi_free, obs.stamp - stamp_prev if stamp_prev is not None else 0.0)
        departure = phi - phi_free
        threshold = self._angle_threshold(obs.stamp, float(handle))
        pos_contact = self._position_contact(obs, phi_free, phi_free_prev)
        if pos_contact is None:
            pos_contact = self._strain_contact(obs, phi_free, phi_free_prev)
        # contact decision on a short average of the departure (camera angle noise ~0.5°)
        a = cfg.contact_smoothing
        self._dep_filt = departure if self._dep_filt is None else self._dep_filt + a * (departure - self._dep_filt)
        raw = self.model.force(phi, phi_free, dirn, float(handle), rate)
        pushing = math.isfinite(raw) and raw > 0
        if pos_contact is not None:
            # the position channel listens: its verdict stands (ten times the angle's SNR)
            self._above = 0
            self._contact = pos_contact
        elif abs(self._dep_filt) > threshold and pushing:
            self._above += 1
            if self._above >= cfg.contact_frames:
                self._contact = True
        else:
            self._above = 0
            if abs(self._dep_filt) < cfg.contact_release_ratio * cfg.contact_angle_threshold or not pushing:
                self._contact = False
        if not self._contact:
            self._slide.center()  # no friction off the wall: the next contact starts on its normal
        if not math.isfinite(raw):
            est = ForceEstimate(obs.stamp, 0.0, dirn, phi_free, phi, departure, self._contact, False,
                                "no stable PRB equilibrium explains the tip angle", raw)
        else:
            sig_cam = cfg.camera_angle_sigma if angle_sigma is None else angle_sigma
            sig_phi = math.hypot(sig_cam, cfg.free_angle_sigma)
            slope = self._force_slope(phi, phi_free, dirn, float(handle), sig_phi, rate)
            sigma = abs(slope) * sig_phi
            fused, fused_sigma, pose, w = raw, sigma, None, 0.0
            if cfg.pose_fusion and self._contact:
                pose = self._pose_force(obs, phi_free, float(handle), rate, raw, dirn, sig_cam)
                fused, fused_sigma, w = pose_force.fuse(raw, sigma, slope, pose)
            force = max(fused, 0.0) if self._contact else 0.0
            pf, ps = (pose.force, pose.sigma) if pose is not None and pose.valid else (math.nan, math.nan)
            est = ForceEstimate(obs.stamp, force, dirn, phi_free, phi, departure, self._contact, True, "", raw,
                                fused_sigma, angle_sigma=sigma, pose_force=pf, pose_sigma=ps, pose_weight=w,
                                pose_reason="" if pose is None else pose.reason)
        self.last = est
        return est

    def _pose_force(self, obs: TipObservation, phi_free: float, handle: float, rate: float, raw: float,
                    dirn: float, sig_cam: float) -> pose_force.PoseForce:
        """The tip-position estimate (``slave.estimation.pose_force``) along ``dirn`` (rad) for
        this frame, started from the angle method's force ``raw`` (N)."""
        cfg = self.config
        noise = pose_force.PoseNoise(cfg.tip_position_sigma, sig_cam, cfg.free_angle_sigma,
                                     cfg.pose_free_position_sigma)
        return pose_force.estimate(self.model, np.asarray(obs.tip, dtype=float), phi_free, handle, rate, noise,
                                   dirn, max(raw, 0.0), self.model.slip_compliance, cfg.pose_max_misfit)

    def _force_slope(self, phi: float, phi_free: float, dirn: float, handle: float, sigma_phi: float,
                     rate: float = 0.0) -> float:
        """dF/dφ (N/rad) of the angle method at ``phi`` (rad), by a central difference over
        ``sigma_phi`` (rad; NaN where the model has no equilibrium); |dF/dφ|·σ_φ is the force's σ."""
        h = max(sigma_phi, math.radians(0.05))
        lo = self.model.force(phi - h, phi_free, dirn, handle, rate)
        hi = self.model.force(phi + h, phi_free, dirn, handle, rate)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            return math.nan
        return (hi - lo) / (2 * h)


def free_rate(prev: float, now: float, dt: float) -> float:
    """Rate of the predicted free tip angle (rad/s) from ``prev`` to ``now`` (rad) over ``dt``
    (s): what sets the wire's sliding speed in its lumen, so its drag (``CatheterModel.drag``);
    0 without an interval or a previous angle."""
    if not (dt > 0 and math.isfinite(prev) and math.isfinite(now)):
        return 0.0
    return (now - prev) / dt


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
