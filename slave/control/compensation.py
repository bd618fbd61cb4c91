"""Motion compensation: eq 6.2 generalised, a phase-indexed repetitive correction on top, and a
supervisor that keeps compensation from ever doing worse than the force PID alone.

The thesis drives the handle with a sinusoid in phase with the tissue, advanced by the
handle→tip delay: d_m(t) = d_org(t + τ_d) (eq 6.2). Here d_org is the *predicted tissue
motion mapped through the inverse static map*, so the free-space tip moves along the
tissue's motion axis n by as much as the tissue does (the contact deformation — and so the
force — then stays put), and the delay comes from the identified handle response at the
estimated frequency:

    s⁺   = Σ_k ŝ_k(t + τ_d(k·f)) / |G_r(k·f)|      each predicted harmonic advanced by τ_d at its own
                                                  frequency (eq 6.2), its amplitude lost in the lag restored
    φ_ff = P_n⁻¹(P_n(φ_base) + g·s⁺)                 free angle moving the free tip by s⁺ along n
    Δφ   = σ·[(φ_ff − φ_base) + u(θ)]                feed-forward and repetitive correction

with P_n(φ) = n·p_free(φ) from the PRB model, φ_base the force loop's free-angle base, g
``Compensation.feedforward_gain``, ŝ_k the k-th harmonic of the tissue filter's motion model
(the first ``feedforward_harmonics`` of them: the handle's speed limit binds on the fundamental
already), τ_d and G_r the phase delay and gain of what the actuation inverse leaves of the
handle→tip response (with ``mean_feedforward``, the slow breathing drift of the tissue's mean
since compensation started is fed forward too), and u(θ) the repetitive correction of
``slave.control.repetitive`` indexed by the estimated tissue phase θ. The force PID trims on
top (φ*_cmd = φ_base + Δφ).

The repetitive correction and the supervisor learn from the force ripple the slave can see
without its force model (``Compensation.ripple_signal`` = ``indentation``): the tip's
indentation of the tissue, tissue marker against tip along the motion axis in each frame,
less its mean over the last period (``IndentationRipple``). A force estimate whose own error
beats with the heart would otherwise hide a ripple compensation makes, or show one it does not.

The periodic offset (feed-forward and correction) is also scaled by ``speed_cap`` so that the
knob speed it asks for stays within ``Compensation.speed_share`` of the handle's speed limit:
its peak free-tip speed (each harmonic's k·ω·|c_k|/|G_r|) through the inverse map's local slope
and the creep cancellation's 1/(1 − β). A faster motion is clipped by the stage into a slower,
later one than the one the advance by τ_d was computed for, and the force loop's trim and the
play crossings need speed too. Below ``Compensation.min_speed_cap`` compensation is off: the
handle would follow too little of the motion, too late.

σ ∈ [0, 1] is the supervisor's scale (``CompensationSupervisor``): 0 without a lock on the
tissue motion; capped at |G_r(f)|/``min_residual_gain`` where the actuator no longer follows
the tissue's frequency; and halved whenever the ripple with compensation, measured over
``review_s``, does not go below (1 + ``review_margin``) × the ripple the PID alone left just
before compensation started (0 when it does not twice in a row). Every
change of σ's reason is reported (an event on ``slave/event``).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.units import GF
from slave.config import Compensation
from slave.control.repetitive import PhaseCorrection
from slave.estimation.model import CatheterModel
from slave.estimation.tissue import TissueEstimate, TissueMotionEstimator


@dataclass(frozen=True)
class ScaleDecision:
    """The supervisor's target scale and why (``reason`` names the limit that sets it)."""

    scale: float
    reason: str


class RippleMeter:
    """RMS of the force error (N) over a sliding time window (s)."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, float]] = deque()
        self._sum = 0.0

    def clear(self) -> None:
        self._samples.clear()
        self._sum = 0.0

    def add(self, t: float, error: float) -> None:
        self._samples.append((t, error * error))
        self._sum += error * error
        while self._samples and self._samples[0][0] < t - self.window_s:
            self._sum -= self._samples.popleft()[1]

    @property
    def span(self) -> float:
        """Time covered, s."""
        return self._samples[-1][0] - self._samples[0][0] if len(self._samples) > 1 else 0.0

    @property
    def rms(self) -> float:
        n = len(self._samples)
        return math.sqrt(max(self._sum, 0.0) / n) if n else math.nan


class IndentationRipple:
    """The periodic part of the tip's indentation of the tissue (``TissueSample.indentation``),
    as a force-equivalent error.

    The indentation less its mean over the last tissue period (a trailing one-period mean holds
    no harmonic of the period, so what is left is the ripple, undelayed), times a nominal tissue
    stiffness k and negated: e = −k·(δ − δ̄) (N), the force error a ripple δ − δ̄ of the indentation
    makes (more indentation, more force). It sees the true force ripple through the camera's
    kinematics alone, whatever the force estimate's own error."""

    def __init__(self, stiffness: float) -> None:
        if not (math.isfinite(stiffness) and stiffness > 0):
            raise ValueError(f"stiffness must be finite and > 0, got {stiffness!r}")
        self.stiffness = float(stiffness)
        self._samples: deque[tuple[float, float]] = deque()

    def clear(self) -> None:
        self._samples.clear()

    def error(self, t: float, indentation: float, freq_hz: float) -> float | None:
        """Force-equivalent error (N) of the indentation (m) at frame time t (s), with the tissue
        at ``freq_hz``; None until a full period of samples is held."""
        if not (math.isfinite(indentation) and math.isfinite(freq_hz) and freq_hz > 0):
            return None
        period = 1.0 / freq_hz
        self._samples.append((t, indentation))
        while len(self._samples) > 2 and self._samples[1][0] <= t - period:
            self._samples.popleft()  # keep one sample at or before t − T to interpolate from
        t0 = t - period
        if len(self._samples) < 4 or self._samples[0][0] > t0:
            return None
        # time-weighted (trapezoid) mean over exactly [t − T, t]: frames drop irregularly
        ts = np.fromiter((s[0] for s in self._samples), float)
        vs = np.fromiter((s[1] for s in self._samples), float)
        v0 = float(np.interp(t0, ts, vs))
        keep = ts > t0
        ts = np.concatenate(([t0], ts[keep]))
        vs = np.concatenate(([v0], vs[keep]))
        mean = float(np.sum(0.5 * (vs[1:] + vs[:-1]) * np.diff(ts))) / period
        return -self.stiffness * (indentation - mean)


class CompensationSupervisor:
    """Decides the feed-forward scale σ: lock, what the actuator follows, and measured benefit.

    States: ``waiting`` (no lock yet) → ``reference`` (PID alone, its ripple measured for
    ``reference_s``) → ``on`` (σ up to its cap; every ``review_s`` the compensated ripple is
    compared with the reference and σ halved when it is worse, and set to 0 when it is worse at
    two reviews in a row). ``seed_reference`` skips the
    measurement when the PID alone has just run in force mode (``seeded``). A lost lock sets σ to 0
    until it is back; the reference is kept (``reset`` on a mode change starts afresh)."""

    def __init__(self, config: Compensation) -> None:
        self.config = config
        self.state = "waiting"
        self.reference_rms: float | None = None
        self.benefit_cap = 1.0
        # the meters hold a little more than they must span (samples arrive at frame times)
        self._meter = RippleMeter(1.1 * config.reference_s)
        self._review = RippleMeter(1.1 * config.review_s)
        self._since: float | None = None
        self.last_review_rms: float | None = None
        self._failures = 0
        """Consecutive reviews that found the compensated ripple worse than the reference."""
        self._signal = ("indentation ripple (force-equivalent)" if config.ripple_signal == "indentation"
                        else "force ripple")

    def reset(self) -> None:
        self.__init__(self.config)

    def seed_reference(self, rms: float) -> None:
        """Take the PID-only ripple (N RMS) measured just before compensation was asked for."""
        if math.isfinite(rms):
            self.reference_rms = rms
            self.state = "seeded"

    def observe(self, t: float, error: float) -> None:
        """One force-error sample (N) at time t (s), while in force mode with compensation asked."""
        if self.state == "reference":
            self._meter.add(t, error)
            if self._meter.span >= self.config.reference_s:
                self.reference_rms = self._meter.rms
                self.state = "on"
                self._since = t
                self._review.clear()
        elif self.state == "on":
            self._review.add(t, error)
            assert self._since is not None
            if t - self._since >= self.config.review_s + self.config.ramp_s and self._review.span >= self.config.review_s:
                self.last_review_rms = self._review.rms
                if (self.reference_rms is not None
                        and self.last_review_rms > (1.0 + self.config.review_margin) * self.reference_rms):
                    # halved once; worse again at half scale, off: halving on would leave a
                    # worse-than-PID ripple on for one more review each time
                    self._failures += 1
                    self.benefit_cap = 0.5 * self.benefit_cap if self._failures < 2 else 0.0
                else:
                    self._failures = 0
                self._since = t
                self._review.clear()

    def decide(self, t: float, locked: bool, residual_gain: float) -> ScaleDecision:
        cfg = self.config
        if not locked:
            if self.state == "reference":  # the reference is measured on a locked motion
                self.state = "waiting"
                self._meter.clear()
            return ScaleDecision(0.0, "no lock on the tissue motion")
        if self.state == "seeded":
            self.state = "on"
            self._since = t
            self._review.clear()
        if self.state == "waiting":
            self.state = "reference"
            self._meter.clear()
        if self.state == "reference" and cfg.reference_s <= 0:
            self.state, self._since = "on", t
        if self.state == "reference":
            return ScaleDecision(0.0, "measuring the force ripple with the PID alone")
        follow = min(1.0, residual_gain / cfg.min_residual_gain) if cfg.min_residual_gain > 0 else 1.0
        if self.benefit_cap < 0.1:
            return ScaleDecision(0.0, f"compensation off: the {self._signal} with it did not go below "
                                      f"{1 + cfg.review_margin:.2f} × the PID-only {_gf(self.reference_rms)} gf RMS")
        if self.benefit_cap < follow:
            return ScaleDecision(self.benefit_cap, f"scaled to {self.benefit_cap:.2f}: the {self._signal} with compensation "
                                                   f"({_gf(self.last_review_rms)} gf RMS) did not go below "
                                                   f"{1 + cfg.review_margin:.2f} × the PID-only {_gf(self.reference_rms)} gf")
        if follow < 1.0:
            return ScaleDecision(follow, f"scaled to {follow:.2f}: the actuator follows only {residual_gain:.2f} "
                                         "of the motion at the tissue frequency")
        return ScaleDecision(1.0, "feed-forward at full scale")


SPEED_CHECK_S = 0.05
"""Interval between checks of the periodic offset's handle speed, s (the motion model changes slowly)."""
SPEED_CAP_REPORT = 0.95
"""The speed cap is named in the supervisor's reason below this factor."""


def _gf(v: float | None) -> str:
    return "?" if v is None or not math.isfinite(v) else f"{v / GF:.1f}"


class MotionCompensator:
    """Feed-forward free-angle offset (rad) from the predicted tissue motion."""

    def __init__(self, config: Compensation, model: CatheterModel | None, residual: Any,
                 contact_direction: float, delay_model: Any = None, speed_max: float = 0.0,
                 handle_gain: float = 1.0) -> None:
        self.config = config
        self.speed_max = float(speed_max)
        """The handle's speed limit (m/s) the periodic offset's share of is ``config.speed_share`` (0: no cap)."""
        self.handle_gain = float(handle_gain)
        """Knob excursion per unit of the map's handle excursion at the tissue's rates
        (``ActuationInverse.fast_gain``: the creep cancellation's amplification)."""
        self.model = model
        self.residual = residual
        """What is left of the handle→tip response after the actuation inverse (HandleResponse)."""
        self.delay_model = delay_model
        """Optional measured τ_d(f) table (``DelayModel``) to use instead of the residual's phase delay."""
        self.axis = contact_direction
        """Tissue motion axis (rad): its positive direction is the wall normal, toward the catheter."""
        if model is not None:
            model.prepare_normal_tables(contact_direction)
        self.correction = (PhaseCorrection(config.repetitive_harmonics, config.repetitive_gain,
                                           config.repetitive_leak, config.repetitive_max_hz,
                                           math.radians(config.repetitive_max_deg))
                           if config.repetitive_harmonics > 0 else None)
        self.supervisor = CompensationSupervisor(config)
        self.scale = 0.0
        self.reason = ""
        self._reason_changed = False
        self._t: float | None = None
        self._mean_ref: float | None = None
        self.last_offset = 0.0
        self.last_delay = 0.0
        self.last_gain = 1.0
        self.speed_cap = 1.0
        """Factor (0..1] on the periodic offset that keeps its handle speed within its share of the limit."""
        self.last_handle_speed = 0.0
        """Peak handle speed (m/s) the unscaled periodic offset asked for at the last check."""
        self.too_fast = False
        """The speed cap is below ``config.min_speed_cap``: compensation off."""
        self._cap_t: float | None = None

    def reset(self) -> None:
        self.last_offset = 0.0
        self.scale = 0.0
        self.speed_cap = 1.0
        self.too_fast = False
        self._cap_t = None
        self._t = None
        self._mean_ref = None
        self.supervisor.reset()
        if self.correction is not None:
            self.correction.reset()

    def delay(self, freq_hz: float) -> float:
        """τ_d(f) (s): the measured table when there is one, else the residual response's."""
        if self.delay_model is not None:
            return float(self.delay_model.delay(freq_hz))
        return self.residual.delay(freq_hz) if self.residual is not None else 0.0

    def delay_and_gain(self, freq_hz: float) -> tuple[float, float]:
        """τ_d(f) (s) and the residual amplitude ratio at f."""
        gain = self.residual.gain(freq_hz) if self.residual is not None else 1.0
        return self.delay(freq_hz), gain

    def take_reason_change(self) -> str | None:
        """The supervisor's new reason when it changed since the last call (for an event)."""
        if self._reason_changed:
            self._reason_changed = False
            return self.reason
        return None

    def observe_error(self, t: float, error: float, tissue: TissueEstimate | None, clamped: bool) -> None:
        """Force error e = F_ref − F (N) observed for the instant ``t`` (s; a camera frame's time
        for a sensorless estimate): feeds the supervisor and, unless the envelope ``clamped``
        the command, the repetitive correction at the tissue phase of that instant."""
        if not math.isfinite(error):
            return
        self.supervisor.observe(t, error)
        c = self.correction
        if c is None or tissue is None or not math.isfinite(tissue.frequency_hz):
            return
        if clamped or self.scale <= 0.0:
            c.pause(t)
            return
        extra = self.config.repetitive_extra_delay_s
        c.update(t, error, tissue.phase, tissue.frequency_hz, lambda f: self.delay(f) + extra,
                 self.scale * self.speed_cap, self.residual.gain if self.residual is not None else None)

    def _locked(self, tissue: TissueEstimate | None) -> bool:
        return (tissue is not None and math.isfinite(tissue.frequency_hz)
                and tissue.confidence >= self.config.min_confidence)

    def _ramp(self, target: float, now: float) -> None:
        dt = 0.0 if self._t is None else max(now - self._t, 0.0)
        self._t = now
        step = dt / self.config.ramp_s if self.config.ramp_s > 0 else 1.0
        self.scale = min(max(target, self.scale - step), self.scale + step)

    def feedforward(self, tissue: TissueEstimate | None, now: float, phi_base: float,
                    predictor: TissueMotionEstimator | None = None) -> float:
        """Free-angle offset (rad) to add to the force loop's base φ* at time ``now``."""
        m = self.model
        # a motion model to predict from; locked: confident enough to start or keep compensating
        usable = (m is not None and predictor is not None and tissue is not None
                  and math.isfinite(tissue.frequency_hz))
        locked = usable and self._locked(tissue)
        gain = self.residual.gain(tissue.frequency_hz) if usable and self.residual is not None else 1.0
        decision = self.supervisor.decide(now, locked, gain)
        if locked and (self._cap_t is None or now - self._cap_t >= SPEED_CHECK_S):
            self._cap_t = now
            self._update_speed_cap(phi_base, predictor, tissue.frequency_hz)
        reason, target = decision.reason, decision.scale
        if locked and self.too_fast:
            reason, target = (f"compensation off: the tissue moves faster than the handle follows (under "
                              f"{self.config.min_speed_cap:.0%} of the motion within {self.config.speed_share:.0%} "
                              f"of its {self.speed_max * 1e3:.0f} mm/s)"), 0.0
        elif locked and self.speed_cap < SPEED_CAP_REPORT:
            reason += (f"; the periodic motion scaled to {self.config.speed_share:.0%} of the handle's "
                       f"{self.speed_max * 1e3:.0f} mm/s")
        if reason != self.reason:
            self.reason = reason
            self._reason_changed = True
        self._ramp(target, now)
        # a lost lock ramps the offset out like any other cut, on the last motion model: a step
        # to 0 would jolt the force by the whole fed-forward excursion
        if not usable or self.scale <= 0.0:
            self.last_offset = 0.0
            if not locked:
                self._mean_ref = None
            return 0.0
        tau = self.delay(tissue.frequency_hz)
        self.last_delay, self.last_gain = tau, gain
        # eq 6.2, d_m(t) = d_org(t + τ_d), harmonic by harmonic: each advanced by τ_d at its own
        # frequency and divided by what the residual lag leaves of its amplitude there
        periodic = predictor.predict_periodic(now, self.delay, self.residual.gain if self.residual is not None else None,
                                             harmonics=self.config.feedforward_harmonics)
        if not math.isfinite(periodic):
            self.last_offset = 0.0
            return 0.0
        if self._mean_ref is None:
            self._mean_ref = tissue.mean
        g = self.config.feedforward_gain
        drift = g * (tissue.mean - self._mean_ref) if self.config.mean_feedforward else 0.0
        phi_ff = m.angle_for_normal_shift(phi_base, drift + g * periodic, self.axis)
        offset = phi_ff - phi_base
        if self.correction is not None:
            offset += self.correction.value(tissue.phase, tissue.frequency_hz)
        offset *= self.scale * self.speed_cap
        self.last_offset = offset
        return offset

    def _update_speed_cap(self, phi_base: float, predictor: TissueMotionEstimator, freq_hz: float) -> None:
        """``speed_cap`` from the peak handle speed the unscaled periodic offset asks for: the
        fed-forward motion's speed bound (``periodic_rate``) and the correction's (Σ k·ω·|C_k|),
        each turned into handle speed by the inverse map's local slope at ``phi_base`` and the
        creep cancellation's gain."""
        share = self.config.speed_share
        m = self.model
        if not (share > 0 and self.speed_max > 0) or m is None:
            self.speed_cap = 1.0
            return
        gain = self.residual.gain if self.residual is not None else None
        rate_s = self.config.feedforward_gain * predictor.periodic_rate(gain, harmonics=self.config.feedforward_harmonics)
        ds, dphi = 0.5e-3, 1e-3  # finite-difference steps: normal shift (m), free angle (rad)
        dh_ds = abs(m.handle_for_angle(m.angle_for_normal_shift(phi_base, ds, self.axis))
                    - m.handle_for_angle(m.angle_for_normal_shift(phi_base, -ds, self.axis))) / (2 * ds)
        dh_dphi = abs(m.handle_for_angle(phi_base + dphi) - m.handle_for_angle(phi_base - dphi)) / (2 * dphi)
        rate_u = self.correction.peak_rate(freq_hz) if self.correction is not None else 0.0
        speed = self.handle_gain * (dh_ds * (rate_s if math.isfinite(rate_s) else 0.0) + dh_dphi * rate_u)
        self.last_handle_speed = speed
        budget = share * self.speed_max
        self.speed_cap = min(1.0, budget / speed) if speed > 0 else 1.0
        floor = self.config.min_speed_cap
        self.too_fast = self.speed_cap < (1.1 * floor if self.too_fast else floor)
