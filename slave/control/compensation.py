"""Motion compensation: eq 6.2 generalised, a phase-indexed repetitive correction on top, and a
supervisor that keeps compensation from ever doing worse than the force PID alone.

The thesis drives the handle with a sinusoid in phase with the tissue, advanced by the
handle→tip delay: d_m(t) = d_org(t + τ_d) (eq 6.2). Here d_org is the *predicted tissue
motion mapped through the inverse static map*, so the free-space tip moves along the
tissue's motion axis n by as much as the tissue does (the contact deformation — and so the
force — then stays put), and the delay comes from the identified handle response at the
estimated frequency:

    s⁺   = ŝ(t + τ_d(f))                         Kalman prediction over the delay (eq 6.2)
    φ_ff = P_n⁻¹(P_n(φ_base) + g·(s⁺ − s_ref))    free angle moving the free tip by s⁺ − s_ref along n
    Δφ   = σ·[(φ_ff − φ_base) / |G_r(f)| + u(θ)]  amplitude lost in the residual lag; correction

with P_n(φ) = n·p_free(φ) from the PRB model, φ_base the force loop's free-angle base, g
``Compensation.feedforward_gain``, s_ref the tissue's Fourier mean (or, with
``mean_feedforward``, where that mean stood when compensation started, so the slow breathing
drift is fed forward too), τ_d and G_r the phase delay and gain of what the actuation inverse
leaves of the handle→tip response, and u(θ) the repetitive correction of
``slave.control.repetitive`` indexed by the estimated tissue phase θ. The force PID trims on
top (φ*_cmd = φ_base + Δφ).

σ ∈ [0, 1] is the supervisor's scale (``CompensationSupervisor``): 0 without a lock on the
tissue motion; capped at |G_r(f)|/``min_residual_gain`` where the actuator no longer follows
the tissue's frequency; and halved whenever the force ripple with compensation, measured over
``review_s``, exceeds the ripple the PID alone left just before compensation started. Every
change of σ's reason is reported (an event on ``slave/event``).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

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


class CompensationSupervisor:
    """Decides the feed-forward scale σ: lock, what the actuator follows, and measured benefit.

    States: ``waiting`` (no lock yet) → ``reference`` (PID alone, its ripple measured for
    ``reference_s``) → ``on`` (σ up to its cap; every ``review_s`` the compensated ripple is
    compared with the reference and σ halved when it is worse). ``seed_reference`` skips the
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
                    self.benefit_cap *= 0.5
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
            return ScaleDecision(0.0, f"compensation off: its ripple exceeded the PID-only "
                                      f"{_gf(self.reference_rms)} gf RMS")
        if self.benefit_cap < follow:
            return ScaleDecision(self.benefit_cap, f"scaled to {self.benefit_cap:.2f}: the ripple with compensation "
                                                   f"({_gf(self.last_review_rms)} gf RMS) exceeded the PID-only "
                                                   f"{_gf(self.reference_rms)} gf")
        if follow < 1.0:
            return ScaleDecision(follow, f"scaled to {follow:.2f}: the actuator follows only {residual_gain:.2f} "
                                         "of the motion at the tissue frequency")
        return ScaleDecision(1.0, "feed-forward at full scale")


def _gf(v: float | None) -> str:
    return "?" if v is None or not math.isfinite(v) else f"{v / GF:.1f}"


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

    def reset(self) -> None:
        self.last_offset = 0.0
        self.scale = 0.0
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
        c.update(t, error, tissue.phase, tissue.frequency_hz, lambda f: self.delay(f) + extra, self.scale,
                 self.residual.gain if self.residual is not None else None)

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
        locked = m is not None and predictor is not None and self._locked(tissue)
        gain = self.residual.gain(tissue.frequency_hz) if locked and self.residual is not None else 1.0
        decision = self.supervisor.decide(now, locked, gain)
        if decision.reason != self.reason:
            self.reason = decision.reason
            self._reason_changed = True
        self._ramp(decision.scale, now)
        if not locked or self.scale <= 0.0:
            self.last_offset = 0.0
            if not locked:
                self._mean_ref = None
            return 0.0
        tau = self.delay(tissue.frequency_hz)
        self.last_delay, self.last_gain = tau, gain
        ahead = predictor.predict(now + tau)  # eq 6.2: d_m(t) = d_org(t + τ_d)
        if not math.isfinite(ahead):
            self.last_offset = 0.0
            return 0.0
        if self._mean_ref is None:
            self._mean_ref = tissue.mean
        g = self.config.feedforward_gain
        drift = g * (tissue.mean - self._mean_ref) if self.config.mean_feedforward else 0.0
        # the slow drift passes the residual lag unchanged; the periodic part loses |G_r(f)|
        phi_slow = m.angle_for_normal_shift(phi_base, drift, self.axis) if drift else phi_base
        phi_ff = m.angle_for_normal_shift(phi_base, drift + g * (ahead - tissue.mean), self.axis)
        offset = (phi_slow - phi_base) + (phi_ff - phi_slow) / max(gain, 0.2)
        if self.correction is not None:
            offset += self.correction.value(tissue.phase, tissue.frequency_hz)
        offset *= self.scale
        self.last_offset = offset
        return offset
