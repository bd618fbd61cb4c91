"""The slave's core: one place where sense → estimate → control → safety → actuate happens.

``SlaveCore.tick(now)`` runs one loop iteration against the device interfaces of
``slave.devices`` (hardware drivers or the simulator's twins). Operator input arrives
already validated by the transport (``submit_target``, ``submit_command``); the core checks
it again and never acts on a non-finite or out-of-range value. The core owns the watchdog
(no valid target for longer than ``limits.watchdog_timeout`` while enabled), camera and
device staleness, force limits and fault latching. Every fault and rejection becomes an
``Event`` (``drain_events``) for ``slave/event``.

States: the core starts *disabled* (handle held where it is) unless
``SlaveConfig.start_enabled``; ``enable`` starts following targets (mode ``hold`` until one
arrives); ``disable`` holds; ``estop`` latches a fault; ``reset`` clears the faults whose
cause has gone. With any fault latched the handle is held (safe hold), or — after the hard
force limit — driven back to relaxed (``limits.handle_min``).

Clock: ``now`` is whatever clock the devices stamp with (``time.monotonic()`` on hardware,
simulated time in scenarios); target stamps are the sender's clock and are not compared
with it (the transport checks their age).
"""
from __future__ import annotations

import copy
import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from shared.contract.targets import Command, CommandKind, Mode, ServoTarget
from slave import safety
from slave.config import ForceGains, SlaveConfig
from slave.control.angle import AngleController
from slave.control.actuation import ActuationInverse
from slave.control.force import ForceController, scheduled_gains
from slave.control.compensation import IndentationRipple, MotionCompensator, RippleMeter
from slave.devices import Actuator, AnalogSource, DeviceError, ForceSensor, TipObservation, TipTracker, Wrench
from slave.estimation.bands import band_posteriors, force_band
from slave.estimation.force import ForceEstimate, ForceEstimator
from slave.estimation.model import CatheterModel
from slave.estimation.strain import StrainAngle, StrainHistory, StrainReading, fuse_angles
from slave.estimation.tissue import TissueEstimate, TissueMotionEstimator
from slave.estimation.tissue_source import TissueSample, TissueSource
from slave.worker import LatestWorker, WorkerLost


CLAMP_HOLD_S = 0.1
"""After the safety envelope clamped a force-mode command, the repetitive correction does not
learn for this long (s): the error then is the actuator's limit."""
HANDLE_LOG_MAX = 4096
"""Handle samples kept for a worker process between two frames (8 s at 500 Hz): after a longer
gap its copy of the handle response steps over the rest at once."""
BUSY_TOLERANCE = 0.05e-3
"""Handle lag behind its setpoint (m) above which the slave reports itself busy (CRTK ``is_busy``)."""


@dataclass(frozen=True)
class Event:
    """Something for ``slave/event``: ``kind`` is ``rejected``, ``fault``, ``cleared``, ``command``,
    ``mode`` or ``compensation`` (the feed-forward's scale and why); ``reason`` says why;
    ``stamp`` on the core's clock (s)."""

    kind: str
    reason: str
    stamp: float


@dataclass(frozen=True)
class SlaveState:
    """The outcome of one tick (SI units)."""

    t: float
    enabled: bool
    mode: str
    motion_compensation: bool
    handle: float | None
    """Measured handle displacement, m (None when the actuator cannot be read)."""
    handle_setpoint: float
    """Handle position commanded this tick, m (always within the limits)."""
    tip: tuple[float, float, float] | None
    """Latest tip pose [x, y, phi] (m, m, rad)."""
    tip_stamp: float | None
    free_tip_angle: float | None
    """Free-space tip angle expected from the handle, rad."""
    force_estimate: float | None
    """Sensorless contact-force magnitude, N (None when it cannot be estimated)."""
    force_estimate_valid: bool
    force_measured: float | None
    """Force-sensor magnitude, N (None without a sensor)."""
    force_feedback: float | None
    """The force the controller and the limits act on, N."""
    band: str | None
    contact: bool
    faults: tuple[str, ...]
    fault_reasons: dict[str, str]
    rejected: int
    tissue: TissueEstimate | None
    loop_period: float
    loop_overruns: int
    shape: np.ndarray | None = field(default=None, compare=False)
    strain_angle: float | None = None
    """Tip angle from the optical strain sensor, rad (None without one)."""
    force_estimate_sigma: float | None = None
    """Standard deviation of ``force_estimate``, N."""
    force_estimate_reason: str | None = None
    """Why there is no valid estimate (None when there is one)."""
    force_range: str | None = None
    """Force range of the estimate: ``insufficient`` | ``safe`` | ``excessive`` (ch. 5)."""
    force_range_posteriors: dict[str, float] | None = None
    """P(range | estimate) per range (``shared.bands.band_posteriors``)."""
    force_source: str | None = None
    """What the force estimate came from: ``camera``, ``strain`` or ``camera+strain``."""
    tissue_source: str | None = None
    """What the last tissue measurement came from: ``camera`` (the tissue marker), ``tip`` (the
    tip's motion in contact) or None (no measurement: see ``tissue_reason``)."""
    tissue_reason: str | None = None
    """Why the last frame gave no tissue measurement (None when it gave one)."""
    is_homed: bool = False
    """The handle actuator's position is known (it answers and reports no fault)."""
    is_busy: bool = False
    """The handle is on its way to a setpoint (the stage reports motion, or lags the setpoint)."""

    @property
    def operating_state(self) -> str:
        """CRTK operating state: ``FAULT`` (a fault latched), ``DISABLED``, ``PAUSED`` (enabled,
        holding the handle: no target being followed) or ``ENABLED`` (following targets)."""
        if self.faults:
            return "FAULT"
        if not self.enabled:
            return "DISABLED"
        return "PAUSED" if self.mode == "hold" else "ENABLED"

    def measured(self) -> dict[str, Any]:
        """The ``slave/measured`` body (the endpoint adds ``v``/``seq``/``stamp``)."""
        tis = self.tissue
        return {
            "operating_state": self.operating_state,
            "is_homed": self.is_homed,
            "is_busy": self.is_busy,
            "mode": self.mode,
            "enabled": self.enabled,
            "motion_compensation": self.motion_compensation,
            "handle": self.handle,
            "handle_setpoint": self.handle_setpoint,
            "tip": list(self.tip) if self.tip is not None else None,
            "free_tip_angle": self.free_tip_angle,
            "force_estimate": self.force_estimate,
            "force_estimate_valid": self.force_estimate_valid,
            "force_measured": self.force_measured,
            "band": self.band,
            "contact": self.contact,
            "faults": list(self.faults),
            "rejected": self.rejected,
            "tissue_position": tis.position - tis.mean if tis is not None else None,
            "tissue_source": self.tissue_source,
            "tissue_reason": self.tissue_reason,
            "tissue_frequency": tis.frequency_hz if tis is not None else None,
            "tissue_phase": tis.phase if tis is not None else None,
            "loop_period": self.loop_period,
            "loop_overruns": self.loop_overruns,
            "strain_angle": self.strain_angle,
            "force_source": self.force_source,
            "force_estimate_sigma": self.force_estimate_sigma,
            "force_estimate_reason": self.force_estimate_reason,
            "force_range": self.force_range,
            "force_range_posteriors": self.force_range_posteriors,
        }

    def feedback(self) -> dict[str, Any]:
        """The ``slave/feedback`` body: the force the operator should feel (N) and its band."""
        return {"force": self.force_feedback if self.force_feedback is not None else 0.0,
                "band": self.band}


class SlaveCore:
    """Sense → estimate → control → safety → actuate, one ``tick`` at a time."""

    def __init__(self, actuator: Actuator, tracker: TipTracker | None,
                 force_sensor: ForceSensor | None = None, calibration: Any = None,
                 config: SlaveConfig | None = None, delay_model: Any = None,
                 strain: AnalogSource | None = None, frame_worker: bool | str = False) -> None:
        self.config = config or SlaveConfig()
        self.actuator = actuator
        self.tracker = tracker
        self.force_sensor = force_sensor
        self.calibration = calibration
        lim = self.config.limits
        self._faults = safety.FaultLatch()
        self._events: list[Event] = []
        self._rejected = 0
        self._enabled = bool(self.config.start_enabled)
        self._mode = Mode.HOLD
        self._target: ServoTarget | None = None
        self._last_target_seq: int | None = None
        self._last_target_time: float | None = None
        self._enabled_since: float | None = None
        self._last_tick: float | None = None
        self._overruns = 0
        self._period = self.config.period
        # actuation
        self._setpoint: float | None = None
        self._hold_position: float | None = None
        self._handle: float | None = None
        self._handle_stamp = -math.inf
        """When the actuator measured ``_handle`` (s, the reading's own stamp): a polled stage
        reports a position up to a poll period old, and the response models must be stepped to
        when the handle was there, not to when the loop read it."""
        self._handle_fed = -math.inf
        """The newest handle stamp fed to the response models."""
        self._actuator_ok = True
        # sensing
        self._obs: TipObservation | None = None
        self._last_obs_time: float | None = None
        self._camera_ok = True
        self._wrench: Wrench | None = None
        self._sensor_ok = True
        self._created: float | None = None
        # optical strain sensor (ch. 4): a tip angle without the camera
        self.strain_source = strain
        self.strain: StrainAngle | None = None
        if strain is not None:
            fibres = getattr(calibration, "strain", None)
            if not fibres:
                raise ValueError("strain: a strain sensor needs a calibration with strain maps (its 'strain' section)")
            self.strain = StrainAngle(fibres, strain.channels, window=self.config.estimation.strain_window)
        self._strain_hist = StrainHistory()
        self._strain_reading: StrainReading | None = None
        self._strain_ok = True
        self._next_strain_est: float | None = None
        self._force_source: str | None = None
        # estimation
        # everything the estimators and controllers know of the catheter comes from the file
        self.model: CatheterModel | None = CatheterModel(calibration) if calibration is not None else None
        self.force_estimator: ForceEstimator | None = (
            ForceEstimator(self.model, self.config.estimation) if self.model is not None else None)
        self.tissue_estimator = TissueMotionEstimator(self.config.estimation)
        self._tissue_view = self.tissue_estimator
        """The filter the loop reads: the estimator itself, or (frame worker) the worker's copy."""
        self.tissue_source = TissueSource(self.config.estimation.contact_direction)
        self._tissue_sample: TissueSample | None = None
        self._force_est: ForceEstimate | None = None
        self._tissue_est: TissueEstimate | None = None
        # frame_worker (real-time runs): the per-frame force estimate runs in a worker, a thread
        # (True or "thread") or a process ("process"); the loop submits each new observation
        # and uses the newest finished estimate
        self._worker: LatestWorker | None = None
        self._handle_log: deque[tuple[float, float]] = deque(maxlen=HANDLE_LOG_MAX)
        if frame_worker and self.force_estimator is not None:
            backend = "thread" if frame_worker is True else str(frame_worker)
            self._worker = (LatestWorker(self._estimate_frame_remote, "force-estimator", backend="process",
                                         prepare=self._with_handle_log, on_start=self._handle_log.clear)
                            if backend == "process"
                            else LatestWorker(self._estimate_frame, "force-estimator", backend=backend))
        self._worker_count = 0
        # control
        # the controllers look ahead by what the actuation inverse leaves of the identified
        # response (its creep share is cancelled), unless given a delay table explicitly;
        # the file's measured τ_d(f) (``calibration.delay``) is the uncancelled plant's
        self.delay_model = delay_model
        self.actuation: ActuationInverse | None = (ActuationInverse(self.model)
                                                   if self.model is not None else None)
        angle_range = self.model.angle_range if self.model is not None else (-0.2, 2.6)
        self._force_ctl = ForceController(self.config.force, (angle_range[0] - 0.05, angle_range[1] + 0.05))
        self._angle_ctl = AngleController(self.config.angle, lim, self.actuation, self.delay_model)
        comp_cfg = self.config.compensation
        if comp_cfg.ripple_signal == "auto":
            comp_cfg = replace(comp_cfg, ripple_signal="indentation" if self._feedback_is_estimate() else "force")
        self._comp = MotionCompensator(comp_cfg, self.model,
                                       self.actuation.residual if self.actuation is not None else None,
                                       self.config.estimation.contact_direction, self.delay_model,
                                       speed_max=self.config.limits.speed_max,
                                       handle_gain=self.actuation.fast_gain if self.actuation is not None else 1.0)
        self._last_state: SlaveState | None = None
        self._fb_filt: float | None = None
        self._last_clamp: float | None = None
        self._comp_est_stamp: float | None = None
        self._indentation = IndentationRipple(self.config.compensation.ripple_stiffness)
        self._pid_ripple = RippleMeter(self.config.compensation.reference_s)
        """Force-error ripple in force mode without compensation: the reference compensation
        must beat when it is switched on next."""
        self._stage_moving = False
        self.last_rejection: str | None = None
        """The reason of the newest rejection (the black box records it with the input)."""

    # ------------------------------------------------------------------ operator input
    def submit_target(self, target: ServoTarget, now: float) -> bool:
        """Take a validated streamed target; returns False (and counts a rejection) when the
        core refuses it anyway: bad value, out of order, or a mode it cannot serve."""
        reason = safety.check_target(target, self.config.limits)
        if reason is None and self._last_target_seq is not None and target.seq <= self._last_target_seq:
            reason = f"target.seq: {target.seq} not after {self._last_target_seq}"
        if reason is None:
            reason = self._mode_unavailable(Mode(target.mode))
        if reason is not None:
            self.note_rejected(reason, now)
            return False
        self._last_target_seq = target.seq
        self._last_target_time = now
        if not self._enabled or self._faults.active():
            return True  # valid and keeps the watchdog fed, but nothing moves until enabled/reset
        mode = Mode(target.mode)
        prev = self._target
        if mode != self._mode or prev is None or prev.motion_compensation != target.motion_compensation:
            self._enter_mode(mode, target.motion_compensation, now)
        self._target = target
        if mode is Mode.ANGLE:
            self._angle_ctl.observe_target(target.value, now)
        return True

    def submit_command(self, cmd: Command, now: float) -> str | None:
        """Act on a validated discrete command; returns why it was refused, or None."""
        kind = CommandKind(cmd.command)
        if kind is CommandKind.ENABLE:
            if self._faults.active():
                reason = f"enable refused: faults latched ({', '.join(self._faults.names())})"
                self.note_rejected(reason, now)
                return reason
            if not self._enabled:
                self._enabled = True
                self._enabled_since = now
                self._last_target_time = None
                self._enter_mode(Mode.HOLD, False, now)
            self._event("command", "enabled", now)
        elif kind is CommandKind.DISABLE:
            self._enabled = False
            self._enter_mode(Mode.HOLD, False, now)
            self._event("command", "disabled", now)
        elif kind is CommandKind.ESTOP:
            self._fault(safety.ESTOP, "emergency stop commanded", now)
            self._enabled = False
        elif kind is CommandKind.RESET:
            self._reset(now)
        return None

    def note_rejected(self, reason: str, now: float) -> None:
        """The transport (or the core) refused a message: count it and report why."""
        self._rejected += 1
        self.last_rejection = str(reason)
        self._event("rejected", str(reason), now)

    def note_event(self, kind: str, reason: str, now: float) -> None:
        """Report something the transport decided (a lease granted or dropped) on ``slave/event``."""
        self._event(kind, reason, now)

    def forget_sequence(self) -> None:
        """A new master commands: its targets' sequence numbers start afresh."""
        self._last_target_seq = None

    def master_lost(self, now: float) -> None:
        """The master's liveliness token went away: safe hold until reset."""
        self._fault(safety.MASTER_LOST, "master liveliness token lost", now)

    def drain_events(self) -> list[Event]:
        """Events since the last call, oldest first."""
        out, self._events = self._events, []
        return out

    @property
    def faults(self) -> list[str]:
        return self._faults.names()

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def state(self) -> SlaveState | None:
        """The last tick's state."""
        return self._last_state

    # ------------------------------------------------------------------ the loop body
    def tick(self, now: float) -> SlaveState:
        """One loop iteration at time ``now`` (s)."""
        if not math.isfinite(now):
            raise ValueError("now: not a finite time")
        if self._created is None:
            self._created = now
        dt = self._period if self._last_tick is None else max(now - self._last_tick, 0.0)
        if self._last_tick is not None and dt > 1.5 * self.config.period:
            self._overruns += 1
        self._period = dt if self._last_tick is not None else self.config.period
        self._last_tick = now
        lim = self.config.limits

        # -- sense
        stage_pos = self._read_actuator(now)
        new_obs = self._read_tracker(now)
        self._read_force_sensor(now)
        strain = self._read_strain(now)

        # -- estimate
        t_handle = min(self._handle_stamp, now)
        if stage_pos is not None and t_handle > self._handle_fed:  # a new handle sample
            self._handle_fed = t_handle
            if self.force_estimator is not None:
                self.force_estimator.advance(t_handle, stage_pos)
                if self._worker is not None and self._worker.backend == "process":
                    self._handle_log.append((t_handle, stage_pos))  # for the worker's copy (_with_handle_log)
            if self.actuation is not None:
                self.actuation.observe_handle(t_handle, stage_pos)
        if new_obs is not None:
            if self._worker is not None:  # the frame's force and tissue work, off this thread
                self._estimate(*self._with_strain(new_obs), tissue=True)
            else:
                if self.force_estimator is not None:
                    self._estimate(*self._with_strain(new_obs))
                self._measure_tissue(new_obs, now)
        elif strain is not None and self.force_estimator is not None and self._camera_stale(now):
            if self._next_strain_est is None or now >= self._next_strain_est - 1e-9:
                self._next_strain_est = now + self.config.estimation.strain_period
                obs = TipObservation(tip=(math.nan, math.nan, strain.angle), stamp=strain.stamp)
                self._estimate(obs, strain.sigma)
                self._force_source = "strain"
        self._collect_estimate(now)
        if self._tissue_est is not None:
            self._tissue_est = self._tissue_view.estimate(now)
        force_meas = self._wrench.planar_magnitude if self._wrench is not None else None
        est = self._force_est
        force_est = est.force if est is not None and est.valid else None
        feedback = self._feedback_force(force_meas, force_est)

        # -- supervision: watchdog, staleness, force limits
        self._supervise(now, force_meas, force_est)
        limit_force = _max_known(force_meas, force_est)

        # -- control
        if self._setpoint is None:
            self._setpoint = stage_pos if stage_pos is not None else lim.handle_min
        if self._faults.active() or not self._enabled:
            if safety.HARD_FORCE in self._faults:
                desired = lim.handle_min
            else:
                if self._hold_position is None:
                    self._hold_position = self._setpoint
                desired = self._hold_position
        else:
            desired = self._control(now, dt, feedback, stage_pos)

        # -- safety envelope: soft back-off, range, rate
        backoff = safety.force_backoff(limit_force, lim)
        if backoff > 0.0:
            desired = min(desired, self._setpoint - backoff * dt)
        cmd = safety.limit_handle(desired, self._setpoint, dt, lim)
        if self._mode is Mode.FORCE and self._enabled and not self._faults.active():
            # anti-windup against every limit the envelope applied
            if backoff > 0.0:
                self._force_ctl.back_calculate(self._free_angle_now(cmd.position))
                self._last_clamp = now
            elif abs(cmd.position - desired) > 1e-9:
                self._force_ctl.reject_last()
                self._last_clamp = now
        self._setpoint = cmd.position
        holding = self._faults.active() or not self._enabled or self._mode is Mode.HOLD
        if backoff > 0.0 and holding and self._hold_position is not None:
            # the back-off ratchets a hold: held where the limit pulled it, not pushed back
            # into the tissue at full speed as soon as the force dips below the limit (a beat)
            self._hold_position = min(self._hold_position, cmd.position)

        # -- actuate
        if self._actuator_ok:
            try:
                self.actuator.command(cmd.position, cmd.speed)
            except DeviceError as exc:
                self._actuator_failed(f"command failed: {exc}", now)

        obs = self._obs
        state = SlaveState(
            t=now, enabled=self._enabled,
            mode=self._mode.value if self._enabled and not self._faults.active() else Mode.HOLD.value,
            motion_compensation=bool(self._target is not None and self._target.motion_compensation
                                     and self._mode is Mode.FORCE),
            handle=stage_pos, handle_setpoint=cmd.position,
            tip=tuple(float(v) for v in obs.tip) if obs is not None else None,
            tip_stamp=obs.stamp if obs is not None else None,
            free_tip_angle=est.free_angle if est is not None else None,
            force_estimate=force_est, force_estimate_valid=bool(est is not None and est.valid),
            force_measured=force_meas, force_feedback=feedback,
            band=force_band(feedback) if feedback is not None else None,
            contact=bool(est.contact) if est is not None else bool(force_meas is not None and force_meas > 0.5 * 9.80665e-3),
            faults=tuple(self._faults.names()), fault_reasons=self._faults.reasons(),
            rejected=self._rejected, tissue=self._tissue_est,
            loop_period=self._period, loop_overruns=self._overruns,
            shape=obs.shape if obs is not None else None,
            strain_angle=self._strain_reading.angle if self._strain_reading is not None else None,
            force_source=self._force_source if est is not None else None,
            **self._estimate_fields(est, force_est),
            tissue_source=self._tissue_sample.source if self._tissue_sample is not None else None,
            tissue_reason=self._tissue_sample.reason if self._tissue_sample is not None else "no frame yet",
            is_homed=self._actuator_ok and stage_pos is not None,
            is_busy=bool(self._stage_moving or (stage_pos is not None
                                                and abs(cmd.position - stage_pos) > BUSY_TOLERANCE)),
        )
        self._last_state = state
        return state

    # ------------------------------------------------------------------ internals
    def _control(self, now: float, dt: float, feedback: float | None, stage_pos: float | None) -> float:
        tgt = self._target
        assert self._setpoint is not None
        if tgt is None or self._mode is Mode.HOLD:
            if self._hold_position is None:
                self._hold_position = self._setpoint
            return self._hold_position
        if self._mode is Mode.HANDLE:
            return float(tgt.value)
        if self._mode is Mode.ANGLE:
            obs = self._obs
            measured = (float(obs.tip[2]), obs.stamp) if obs is not None else None
            contact = bool(self._force_est is not None and self._force_est.contact)
            return self._angle_ctl.step(now, dt, measured, contact)
        # FORCE: PID in free-angle space (+ motion-compensation feed-forward) → actuation inverse
        contact = self._in_contact(feedback)
        if self._force_ctl.base is None:  # entered force mode before the first tick
            self._force_ctl.reset(self._free_angle_now(self._setpoint))
            self.actuation.reset(self._force_ctl.base)
        base = self._force_ctl.base
        offset, centre, gain = 0.0, None, 1.0
        obs = self._ripple_sample(now, float(tgt.value), feedback)
        if obs is not None and not tgt.motion_compensation and not self._force_ctl.seeking:
            self._pid_ripple.add(*obs)
        if tgt.motion_compensation:
            if obs is not None:
                t_obs, error = obs
                tissue = self._tissue_view.estimate(t_obs) if self._tissue_est is not None else None
                clamped = (self.config.compensation.repetitive_pause_on_clamp and self._last_clamp is not None
                           and now - self._last_clamp < CLAMP_HOLD_S)
                self._comp.observe_error(t_obs, error, tissue, clamped)
            offset = self._comp.feedforward(self._tissue_est, now, base, self._tissue_view)
            change = self._comp.take_reason_change()
            if change is not None:
                self._event("compensation", change, now)
            if offset != 0.0:
                centre, gain = base, 1.0  # the compensator already scaled the excursion
        filtered = self._filter_feedback(feedback, dt)
        g = self.config.force
        scale = g.estimated_gain_scale if self._feedback_is_estimate() else 1.0
        kp, ki = self._scheduled_gains(g) if tgt.motion_compensation else (g.kp, g.ki)
        phi_cmd = self._force_ctl.step(float(tgt.value), filtered, contact, dt, offset, kp=kp * scale, ki=ki * scale)
        return self.actuation.handle_for(phi_cmd, centre, gain)

    def _scheduled_gains(self, g: ForceGains) -> tuple[float, float]:
        """Force PID (kp rad/N, ki rad/(N·s)) while compensating: ``scheduled_gains`` at the
        tissue's estimated rate (locked or not: a heart rate the lock check doubts is still
        about the rate) while the feed-forward is on; the PID's own whenever it is off (no
        lock, the supervisor's reference or verdict, a too fast motion), so that compensation
        off is PID-only, and before the filter has timed a cycle (confidence 0: its rate is
        still the prior's)."""
        tissue = self._tissue_est
        if self._comp.scale <= 0.0 or tissue is None or not tissue.confidence > 0.0:
            return g.kp, g.ki
        return scheduled_gains(g.kp, g.ki, tissue.frequency_hz, self.config.compensation)

    def _ripple_sample(self, now: float, target: float, feedback: float | None) -> tuple[float, float] | None:
        """(time, force error in N) for the supervisor and the repetitive correction: the
        indentation ripple of each new frame (``Compensation.ripple_signal``), else the force error."""
        if self._comp.config.ripple_signal != "indentation":
            return self._force_error_sample(now, target, feedback)
        sample = self._tissue_sample
        if sample is None or sample.indentation is None or sample.stamp == self._comp_est_stamp:
            return None
        self._comp_est_stamp = sample.stamp
        tissue = self._tissue_view.estimate(sample.stamp) if self._tissue_est is not None else None
        if tissue is None:
            return None
        error = self._indentation.error(sample.stamp, sample.indentation, tissue.frequency_hz)
        return (sample.stamp, error) if error is not None else None

    def _force_error_sample(self, now: float, target: float, feedback: float | None) -> tuple[float, float] | None:
        """(time, force error F_ref − F in N) for the instant the feedback refers to: each new
        valid sensorless estimate at its camera frame's time, or the sensor's force at ``now``;
        None when there is nothing new."""
        if self._feedback_is_estimate():
            est = self._force_est
            if est is None or not est.valid or est.stamp == self._comp_est_stamp:
                return None
            self._comp_est_stamp = est.stamp
            return est.stamp, target - est.force
        if feedback is None:
            return None
        return now, target - feedback

    def _measure_tissue(self, obs: TipObservation, now: float) -> None:
        """Feed the tissue filter from the frame's tissue marker, else (in contact) the tip's motion;
        an event says when the source changes, and when there is no tissue measurement."""
        if self._force_est is not None:
            contact = bool(self._force_est.contact)
        else:
            contact = self._wrench is not None and self._wrench.planar_magnitude > 0.5 * 9.80665e-3
        sample = self.tissue_source.sample(obs, contact)
        if sample.position is not None:
            self._tissue_est = self.tissue_estimator.update(sample.position, obs.stamp)
        self._note_tissue_sample(sample, now)

    def _note_tissue_sample(self, sample: TissueSample, now: float) -> None:
        """An event when the tissue measurement's source changes (or the measurement goes)."""
        prev = self._tissue_sample
        if prev is None or prev.source != sample.source:
            self._event("tissue", f"tissue measured by the {sample.source}" if sample.source is not None
                        else f"no tissue measurement: {sample.reason}", now)
        self._tissue_sample = sample

    def _filter_feedback(self, force: float | None, dt: float) -> float | None:
        """First-order low-pass of the fed-back force (N) for the PID."""
        if force is None or not math.isfinite(force):
            return None
        g = self.config.force
        tau = g.estimated_tau if self._feedback_is_estimate() else g.measured_tau
        if self._fb_filt is None or tau <= 0:
            self._fb_filt = force
        else:
            self._fb_filt += (1.0 - math.exp(-dt / tau)) * (force - self._fb_filt)
        return self._fb_filt

    def _feedback_is_estimate(self) -> bool:
        return not (self.config.feedback == "measured" and self.force_sensor is not None)

    def _free_angle_now(self, handle: float) -> float:
        """Best guess of the free-space angle (rad) now: the estimator's play state (in a worker
        process: as of its newest estimate), else the map."""
        est = self.force_estimator
        last = self._force_est
        if self._worker is not None and self._worker.backend == "process" and last is not None:
            if math.isfinite(last.free_angle):
                return last.free_angle
        elif est is not None and est.phi_free is not None:
            return est.phi_free
        return self.model.free_angle(handle, 0) if self.model is not None else 0.0

    def _in_contact(self, feedback: float | None) -> bool:
        if self.config.feedback == "estimated" or self.force_sensor is None:
            return bool(self._force_est is not None and self._force_est.contact)
        return feedback is not None and feedback > 0.5 * 9.80665e-3

    def _feedback_force(self, measured: float | None, estimated: float | None) -> float | None:
        if self.config.feedback == "measured" and self.force_sensor is not None:
            return measured
        return estimated

    def _mode_unavailable(self, mode: Mode) -> str | None:
        if mode is Mode.FORCE:
            if self.model is None:
                return "force mode needs a calibration (handle map and PRB model)"
            if self.config.feedback == "measured" and self.force_sensor is None:
                return "force mode: feedback 'measured' needs a force sensor"
            if self.config.feedback == "estimated" and self.force_estimator is None:
                return "force mode: feedback 'estimated' needs a calibration"
        if mode is Mode.ANGLE and self.model is None:
            return "angle mode needs a calibration (handle-to-angle map)"
        return None

    def _enter_mode(self, mode: Mode, compensation: bool, now: float) -> None:
        self._mode = mode
        self._hold_position = None
        phi = self._free_angle_now(self._setpoint) if self._setpoint is not None and self.model is not None else None
        self._force_ctl.reset(phi)
        self._fb_filt = None
        self._angle_ctl.reset(phi)
        if self.actuation is not None:
            self.actuation.reset(phi)
        self._comp.reset()
        if mode is Mode.FORCE and compensation and self._pid_ripple.span >= 0.9 * self._pid_ripple.window_s:
            self._comp.supervisor.seed_reference(self._pid_ripple.rms)
        self._pid_ripple.clear()
        self._event("mode", f"{mode.value}{' +compensation' if compensation and mode is Mode.FORCE else ''}", now)

    def _supervise(self, now: float, force_meas: float | None, force_est: float | None) -> None:
        lim = self.config.limits
        if self._enabled and not self._faults.active():
            ref = self._last_target_time if self._last_target_time is not None else self._enabled_since
            if ref is not None and now - ref > lim.watchdog_timeout:
                self._fault(safety.WATCHDOG, f"no valid target for {now - ref:.3f} s "
                                             f"(> {lim.watchdog_timeout:.3f} s)", now)
            if self.tracker is not None and not self._strain_fresh(now):
                seen = self._last_obs_time if self._last_obs_time is not None else self._enabled_since
                if seen is not None and now - seen > lim.camera_timeout:
                    self._fault(safety.CAMERA, f"camera stale: no tip observation for {now - seen:.3f} s", now)
            if self.strain is not None and self.tracker is None and not self._strain_fresh(now):
                r = self._strain_reading
                self._fault(safety.STRAIN, "strain sensor stale: " + (
                    "no sample" if r is None else f"last sample {now - r.stamp:.3f} s old"), now)
            if (self._mode is Mode.FORCE and self.config.feedback == "measured"
                    and self.force_sensor is not None):
                w = self._wrench
                age = now - w.stamp if w is not None else None
                if age is None or age > lim.force_sensor_timeout:
                    self._fault(safety.FORCE_SENSOR, "force sensor stale: "
                                + ("no sample" if age is None else f"last sample {age:.3f} s old"), now)
        for value, source in ((force_meas, "measured"), (force_est, "estimated")):
            if safety.over_hard_limit(value, lim):
                self._fault(safety.HARD_FORCE, f"{source} force {value / 9.80665e-3:.1f} gf over the hard "
                                               f"limit {lim.hard_force / 9.80665e-3:.1f} gf", now)
                self._enabled = False

    def _fault(self, name: str, reason: str, now: float) -> None:
        if self._faults.set(name, reason):
            self._event("fault", f"{name}: {reason}", now)
            self._hold_position = self._handle if self._handle is not None else self._setpoint
            if name in (safety.ESTOP, safety.ACTUATOR):
                try:
                    self.actuator.stop()
                except DeviceError:
                    pass

    def _reset(self, now: float) -> None:
        lim = self.config.limits
        persisting: set[str] = set()
        if not self._actuator_ok:
            persisting.add(safety.ACTUATOR)
        if not self._camera_ok:
            persisting.add(safety.CAMERA)
        if not self._sensor_ok:
            persisting.add(safety.FORCE_SENSOR)
        if not self._strain_ok:
            persisting.add(safety.STRAIN)
        if self._worker is not None and not self._worker.alive:
            persisting.add(safety.ESTIMATOR)
        st = self._last_state
        if st is not None and (safety.over_hard_limit(st.force_measured, lim)
                               or safety.over_hard_limit(st.force_estimate, lim)):
            persisting.add(safety.HARD_FORCE)
        cleared, kept = self._faults.reset(persisting)
        for name in cleared:
            self._event("cleared", f"{name}: reset", now)
        for name in kept:
            self._event("rejected", f"reset: {name} persists", now)
        if not kept:
            self._last_target_seq = None
            self._last_target_time = None
            self._last_obs_time = now if self._camera_ok else self._last_obs_time
            if self._enabled:
                self._enabled_since = now
            self._enter_mode(Mode.HOLD, False, now)

    def _read_actuator(self, now: float) -> float | None:
        try:
            st = self.actuator.read()
        except DeviceError as exc:
            self._actuator_failed(f"read failed: {exc}", now)
            return None
        if st.fault:
            self._actuator_failed(f"device fault: {st.fault}", now)
            return None
        if not math.isfinite(st.position):
            self._actuator_failed("non-finite position reading", now)
            return None
        self._actuator_ok = True
        self._stage_moving = bool(st.moving)
        self._handle = float(st.position)
        self._handle_stamp = float(st.stamp) if math.isfinite(st.stamp) else now
        return self._handle

    def _actuator_failed(self, reason: str, now: float) -> None:
        self._actuator_ok = False
        self._fault(safety.ACTUATOR, reason, now)

    def _read_tracker(self, now: float) -> TipObservation | None:
        if self.tracker is None:
            return None
        try:
            obs = self.tracker.latest()
        except DeviceError as exc:
            self._camera_ok = False
            self._fault(safety.CAMERA, f"camera error: {exc}", now)
            return None
        self._camera_ok = True
        if obs is None or not all(math.isfinite(v) for v in obs.tip):
            return None
        if self._obs is not None and obs.stamp <= self._obs.stamp:
            return None
        self._obs = obs
        self._last_obs_time = now
        return obs

    def _read_force_sensor(self, now: float) -> None:
        if self.force_sensor is None:
            return
        try:
            w = self.force_sensor.read()
        except DeviceError as exc:
            self._sensor_ok = False
            self._fault(safety.FORCE_SENSOR, f"force sensor error: {exc}", now)
            return
        self._sensor_ok = True
        if w is not None and all(math.isfinite(v) for v in (w.fx, w.fy, w.fz)):
            self._wrench = w

    def _estimate_frame(self, item: tuple[TipObservation, float | None, bool]):
        """On the frame worker: the force estimate, then (``tissue``) the tissue measurement and
        filter update; returns them with a private copy of the filter for the loop to read (the
        loop never reads the filter this thread updates)."""
        obs, angle_sigma, tissue = item
        est = self.force_estimator.update(obs, angle_sigma)
        if not tissue:
            return est, None, None
        sample = self.tissue_source.sample(obs, bool(est.contact))
        view = None
        if sample.position is not None:
            self.tissue_estimator.update(sample.position, obs.stamp)
            view = copy.deepcopy(self.tissue_estimator)
        return est, sample, view

    def _with_handle_log(self, item: tuple[TipObservation, float | None, bool]):
        """(handle samples since the last item, item): what the worker process's copy of the
        estimator must be fed (``advance``) before it estimates this item."""
        log = list(self._handle_log)
        self._handle_log.clear()
        return log, item

    def _estimate_frame_remote(self, msg):
        """``_estimate_frame`` in the worker process, after the loop's handle samples; a tissue
        filter in its answer crosses as its read-only snapshot (a few numbers, not the filter)."""
        log, item = msg
        for t, handle in log:
            self.force_estimator.advance(t, handle)
        out = self._estimate_frame(item)
        if isinstance(out, tuple):
            out = tuple(v.snapshot() if isinstance(v, TissueMotionEstimator) else v for v in out)
        return out

    def _estimate(self, obs: TipObservation, angle_sigma: float | None = None, tissue: bool = False) -> None:
        """The force estimate for a new observation (its tip angle's σ, rad): now, or handed
        to the frame worker (with the frame's tissue work when ``tissue``)."""
        if self._worker is not None:
            try:
                self._worker.submit((obs, angle_sigma, tissue))
            except WorkerLost:
                pass  # _collect_estimate reports it
        else:
            self._force_est = self.force_estimator.update(obs, angle_sigma)

    def _collect_estimate(self, now: float) -> None:
        """Take the frame worker's newest results (a failed one is an estimator fault)."""
        if self._worker is None:
            return
        try:
            res = self._worker.latest()
        except WorkerLost as exc:
            self._fault(safety.ESTIMATOR, f"force estimator lost: {exc}", now)
            return
        if res is None or res.count == self._worker_count:
            return
        self._worker_count = res.count
        if res.error is not None:
            self._fault(safety.ESTIMATOR, f"force estimator failed: {res.error!r}", now)
            return
        self._force_est, sample, view = res.value
        if sample is not None:
            self._note_tissue_sample(sample, now)
        if view is not None:
            self._tissue_view = view
            self._tissue_est = view.estimate(now)

    @property
    def helper_threads(self) -> tuple:
        """Threads of this process the loop relies on (a frame worker thread; a worker process
        shares no lock with the loop), for real-time scheduling."""
        return tuple(w.thread for w in (self._worker, getattr(self.tracker, "worker", None))
                     if w is not None and w.thread is not None)

    def close(self) -> None:
        """Stop the frame worker (if any)."""
        if self._worker is not None:
            self._worker.close()

    @staticmethod
    def _estimate_fields(est: ForceEstimate | None, force_est: float | None) -> dict[str, Any]:
        """The estimate's σ, validity reason, range and range posteriors for SlaveState."""
        if est is None:
            return {"force_estimate_reason": "no estimate yet"}
        if force_est is None:
            return {"force_estimate_reason": est.reason or "not valid"}
        sigma = est.sigma if math.isfinite(est.sigma) else None
        post = band_posteriors(force_est, sigma) if sigma is not None else None
        return {"force_estimate_sigma": sigma, "force_estimate_reason": None,
                "force_range": force_band(force_est), "force_range_posteriors": post}

    def _read_strain(self, now: float) -> StrainReading | None:
        """The strain sensor's windowed tip angle (None without a sensor or a sample yet)."""
        if self.strain is None:
            return None
        try:
            sample = self.strain_source.read()
        except DeviceError as exc:
            self._strain_ok = False
            self._fault(safety.STRAIN, f"strain sensor error: {exc}", now)
            return None
        self._strain_ok = True
        if sample is not None and len(sample.volts) != len(self.strain_source.channels):
            sample = None
        r = self.strain.update(sample)
        if r is not None:
            self._strain_reading = r
            self._strain_hist.push(r)
        return r

    def _strain_fresh(self, now: float) -> bool:
        r = self._strain_reading
        return bool(self._strain_ok and r is not None and now - r.stamp <= self.config.limits.camera_timeout)

    def _camera_stale(self, now: float) -> bool:
        """No camera, or its newest frame is older than ``strain_takeover_s``."""
        if self.tracker is None or self._obs is None:
            return True
        return now - self._obs.stamp > self.config.estimation.strain_takeover_s

    def _with_strain(self, obs: TipObservation) -> tuple[TipObservation, float]:
        """The camera frame, its tip angle fused with the strain angle at its exposure time
        (when there is one), and that angle's σ (rad)."""
        sigma_cam = self.config.estimation.camera_angle_sigma
        got = self._strain_hist.at(obs.stamp) if self.strain is not None and self._strain_ok else None
        if got is None:
            self._force_source = "camera"
            return obs, sigma_cam
        phi, sigma = fuse_angles(float(obs.tip[2]), sigma_cam, *got)
        self._force_source = "camera+strain"
        return TipObservation(tip=(float(obs.tip[0]), float(obs.tip[1]), phi), stamp=obs.stamp,
                              tissue=obs.tissue, shape=obs.shape), sigma

    def _event(self, kind: str, reason: str, now: float) -> None:
        self._events.append(Event(kind=kind, reason=reason, stamp=float(now)))


def _max_known(*values: float | None) -> float | None:
    known = [v for v in values if v is not None and math.isfinite(v)]
    return max(known) if known else None
