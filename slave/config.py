"""Slave configuration: loop rate, safety limits, controller gains, estimator settings.

Everything is SI (m, m/s, N, s, rad); a field in another unit says so in its name. The
configuration is a tree of frozen dataclasses; ``SlaveConfig.from_dict`` / ``to_dict`` turn
it into JSON for the ``slave/config`` queryable and for files, and ``with_overrides`` applies
dotted-key overrides (``{"limits.soft_force": 0.3}``) with a ValueError naming any unknown key
or bad value.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from shared.units import GF, MM


@dataclass(frozen=True)
class Limits:
    """Hard envelope the safety layer enforces on every tick, whatever the input."""

    handle_min: float = 0.0
    """Lowest handle (knob) displacement, m (0 = relaxed, straight tip)."""
    handle_max: float = 21.0 * MM
    """Highest handle displacement, m (thesis ch. 6: the knob travels 0 to about 21 mm)."""
    speed_max: float = 20.0 * MM
    """Handle speed limit, m/s (the stage's 20 mm/s)."""
    soft_force: float = 40.0 * GF
    """Above this contact force (N) the handle backs off toward relaxed."""
    hard_force: float = 60.0 * GF
    """Above this contact force (N) the tip is relaxed and a fault latches until reset."""
    backoff_gain: float = 2.0e-3 / GF / 10.0
    """Back-off speed per newton of excess over the soft limit, (m/s)/N (0.2 mm/s per gf)."""
    watchdog_timeout: float = 0.1
    """No valid target for longer than this (s) while enabled -> safe hold."""
    camera_timeout: float = 0.25
    """No fresh tip observation for longer than this (s) while enabled -> safe hold."""
    force_sensor_timeout: float = 0.05
    """No force sample for longer than this (s) while the force feedback needs it -> safe hold."""
    angle_min: float = math.radians(-5.0)
    """Lowest accepted tip-angle target, rad."""
    angle_max: float = math.radians(150.0)
    """Highest accepted tip-angle target, rad."""
    force_target_max: float = 40.0 * GF
    """Highest accepted contact-force target, N (the soft limit)."""


@dataclass(frozen=True)
class ForceGains:
    """Contact-force PID (ch. 4) in free-angle space: Δφ* = Kp·Δe + Ki·e·dt + Kd·Δė (e in N, φ* in rad)."""

    kp: float = math.radians(0.5) / GF
    """rad/N (0.5° per gf)."""
    ki: float = math.radians(4.0) / GF
    """rad/(N·s) (4°/s per gf of error)."""
    kd: float = 0.0
    """rad·s/N."""
    rate_max: float = math.radians(40.0)
    """Fastest free-angle change the force loop asks for, rad/s."""
    derivative_tau: float = 0.05
    """Low-pass time constant of the derivative term, s."""
    setpoint_rate: float = 20.0 * GF
    """Setpoint ramp, N/s (a step target becomes a ramp: no kick, little overshoot)."""
    approach_rate: float = math.radians(8.0)
    """Free-angle speed while seeking contact (no contact yet), rad/s."""
    measured_tau: float = 0.03
    """Low-pass time constant on the measured force before the PID, s (sensor noise at 1 kHz)."""
    estimated_tau: float = 0.1
    """Low-pass time constant on the estimated force before the PID, s (camera noise at 30 fps)."""
    estimated_gain_scale: float = 0.5
    """Kp and Ki are scaled by this with estimated feedback (more delay and noise in the loop)."""


@dataclass(frozen=True)
class AngleGains:
    """Tip-angle control: feed-forward through the inverse handle map plus an integral trim."""

    ki: float = 0.5
    """Integral trim gain on the measured angle error, 1/s (rad of feed-forward angle per rad·s)."""
    trim_max: float = math.radians(15.0)
    """Largest integral trim, rad."""
    trim_window: float = math.radians(3.0)
    """The trim integrates only while |target − measured| is below this, rad."""
    delay_compensation: bool = True
    """Apply eq 6.1 (command the target predicted τ_d(f) ahead)."""


@dataclass(frozen=True)
class Compensation:
    """Motion compensation (eq 6.2 generalised)."""

    feedforward_gain: float = 1.0
    """Scale on the feed-forward handle motion (1 = the inverse static map as is)."""
    ripple_signal: str = "auto"
    """What the supervisor and the repetitive correction learn from: ``indentation``, the
    ripple of the tip's indentation of the tissue seen by the camera (tissue marker against
    tip, converted with ``ripple_stiffness``), or ``force``, the fed-back force's error (with
    estimated feedback, the estimate's own heartbeat-correlated error then looks like ripple to
    them); ``auto``: ``force`` when the feedback is a force sensor's, else ``indentation``."""
    ripple_stiffness: float = 100.0
    """Nominal tissue stiffness (N/m) turning the indentation ripple into a force-equivalent
    error: it scales the learning rate and the supervisor's figures, not its decisions (those
    compare ripples with one another)."""
    feedforward_harmonics: int = 1
    """Harmonics of the predicted tissue motion fed forward (each advanced by τ_d at its own
    frequency): the handle's speed limit binds on a cardiac wall's fundamental already, so the
    higher ones are left to the repetitive correction, which learns what the actuator can give."""
    speed_share: float = 0.45
    """Share of the handle's speed limit (``Limits.speed_max``) the periodic offset (feed-forward
    and repetitive correction) may ask for at the tissue's frequency; a larger motion is scaled
    down to it (0: no cap). Past the limit the stage clips the command into a slower, later
    motion than the one the advance by τ_d(f) was computed for, and the rest of the speed is the
    force trim's and the play crossings'."""
    min_speed_cap: float = 0.3
    """Below this speed cap (the share of the periodic offset that fits ``speed_share``) the
    feed-forward and the correction are off, on again above 1.1× it: what little of the motion
    the handle could still follow is outweighed by the error of following it late."""
    gain_schedule_hz: tuple = (0.5, 0.6)
    """Tissue rates (Hz, increasing) at which ``kp_schedule`` and ``ki_schedule`` give the force
    PID's gains while compensating (linear in between, held beyond the ends; empty: the PID's
    own gains). Up to about 0.5 Hz the force loop is fast enough to fight what the feed-forward
    leaves, and more proportional action does it with less lag than integral action; at faster
    heart rates the loop's delay (frame, estimate filter, handle lag) brings its proportional
    answer to the ripple late enough to add to it, so that gain comes down. The integral
    gain stays at half the PID's at every rate: it holds the mean force where the
    feed-forward's model is off (a worn catheter's moving wall left the band at a quarter)."""
    kp_schedule: tuple = (2.0, 0.125)
    """Factors on ``ForceGains.kp`` at the ``gain_schedule_hz`` rates."""
    ki_schedule: tuple = (0.5, 0.5)
    """Factors on ``ForceGains.ki`` at the ``gain_schedule_hz`` rates."""
    min_confidence: float = 0.5
    """The tissue estimate must be at least this confident (0..1) before feed-forward starts."""
    mean_feedforward: bool = False
    """Also feed forward the slow drift of the tissue's mean position (respiration), referred
    to where it was when compensation started."""
    repetitive_harmonics: int = 4
    """Harmonics of the phase-indexed repetitive correction (0 = off)."""
    repetitive_gain: float = 0.1
    """Its adaptation gain γ, rad/(N·s), before each harmonic's division by the residual
    response's amplitude ratio (about 0.06° of free angle per gf·s of error: a quarter of
    where the 30 fps estimate's delay makes the learning loop ring on the bench)."""
    repetitive_leak: float = 0.02
    """Its leak λ, 1/s."""
    repetitive_max_hz: float = 4.0
    """Highest harmonic frequency it corrects, Hz."""
    repetitive_extra_delay_s: float = 0.0
    """Lag (s) the correction assumes on top of τ_d(f) between a command and the force it
    sees: the force estimate's own lag behind the frame it is stamped with."""
    repetitive_pause_on_clamp: bool = False
    """The repetitive correction does not learn while the safety envelope clamps the command."""
    repetitive_max_deg: float = 20.0
    """Bound on the correction's summed harmonic amplitudes, degrees of free angle."""
    reference_s: float = 3.0
    """After lock, the force ripple is first measured this long with the PID alone (s): the
    reference compensation must beat."""
    review_s: float = 4.0
    """The compensated ripple is compared with that reference over windows this long (s)."""
    review_margin: float = 0.05
    """Scale the feed-forward down when the compensated ripple exceeds (1 + this) × the reference
    (below 0, compensation would have to cut the ripple by that share to stay on: at 0.3 Hz the
    camera's indentation ripple did not show the cut a compensated force ripple 23 % below the
    PID's had, and -0.1 turned it off)."""
    ramp_s: float = 1.0
    """Feed-forward scale ramp time (s), up or down."""
    min_residual_gain: float = 0.35
    """Below this amplitude ratio of the residual handle response at the tissue frequency the
    actuator is taken not to follow: feed-forward scales with the ratio."""


@dataclass(frozen=True)
class Estimation:
    """Sensorless force estimation and tissue-motion estimation settings."""

    contact_direction: float = math.radians(-90.0)
    """Direction (rad, base frame) of the tissue's force on the tip when it presses: the wall's
    outward normal as the operator gives it (an approximate normal of the set-up); for a wall
    on the bending side (+y) this is -90°. The catheter's own models (response, wall friction,
    free-tip curve) come from the calibration file, never from here."""
    tip_position_sigma: float = 0.12 * MM
    """Standard deviation of the camera's tip position per frame, m (the friction state's
    filter, ``slave.estimation.friction``)."""
    slide_accel_sigma: float = 0.1
    """White-noise acceleration of the tip along the wall in that filter, m/s² (a tip sliding
    at ~30 mm/s turning back at 1-2 Hz)."""
    friction_play_sigmas: float = 3.0
    """Half-width of the friction state's play operator, in standard deviations of the
    filtered tip position: the travel back along the wall that turns the friction from one
    cone edge towards the other."""
    friction_stick_range: float = 0.15 * MM
    """Least half-width of that play, m: the tissue's stick range, its tangential compliance
    times μ·F_n (0.15 mm at 20 gf on the bench tissue: μ 0.3, 400 N/m), which a camera good to
    a few hundredths of a millimetre resolves. Wider than it (3 σ of 0.12 mm: 0.31 mm) the
    lean turned ~8° late after the tip reversed on a 1 Hz moving wall, and the force falling
    through 15 gf read up to 1 gf high."""
    position_contact_threshold: float = 0.5e-3
    """Tip displacement along ``contact_direction`` off the free-space curve, beyond its
    free-space baseline, that signals contact (m): the camera's position noise is ~0.1 mm."""
    position_gate_rate: float = math.radians(12.0)
    """The position channel listens only while the free angle rises slower than this (rad/s):
    a quasi-static push, where the settled push-branch curve holds."""
    position_gate_frames: int = 8
    """Consecutive quasi-static push frames before the position channel listens."""
    position_contact_frames: int = 1
    """Consecutive frames beyond the position threshold before contact is declared (the
    threshold is ~5 σ of the camera's position noise: one frame suffices)."""
    position_warmup_frames: int = 5
    """Frames averaged into the position baseline before the channel may flag contact."""
    position_baseline_s: float = 1.0
    """Time constant (s) of the free-space baseline of the position residual (absorbs the slow
    error of the predicted free angle)."""
    contact_angle_threshold: float = math.radians(0.7)
    """Tip angle departure from the free-space angle that signals contact, rad."""
    contact_rate_allowance: float = 0.06
    """Added to the angle channel's threshold per rad/s of the free angle's rate, s: the
    timing error of the handle response model (lag and creep) under fast knob motion."""
    contact_motion_allowance: float = 0.06
    """Added to the angle channel's threshold per radian of the free angle's recent travel
    (dimensionless: rad of threshold per rad of travel)."""
    contact_motion_time: float = 1.0
    """Memory of that recent travel, s (leaky sum: the lag and creep error fades over ~1 s)."""
    contact_smoothing: float = 0.3
    """Per-frame weight of the new departure in its running average (1 = no averaging): the
    camera angle's noise (~0.5° per frame) must not cross the threshold in free space."""
    contact_release_ratio: float = 0.5
    """Contact clears when the departure falls below this share of the threshold."""
    contact_frames: int = 3
    """Consecutive frames above threshold before contact is declared: with a free-angle
    prediction of little bias (the calibration file's handle map and response) the averaged
    departure's camera noise reaches the threshold on two frames now and then in free space;
    three keep it quiet at one more frame (33 ms at 30 fps) of latency."""
    startup_frames: int = 10
    """Frames averaged at start-up to place the hysteresis (play) state, assuming free space."""
    free_angle_lag: float = -1.0
    """First-order lag (s) of the tip behind the handle map; <0 = take from the calibration."""
    free_angle_dead_time: float = -1.0
    """Dead time (s) of the tip behind the handle; <0 = take from the calibration."""
    strain_contact_threshold: float = math.radians(0.25)
    """Tip angle held back from the free angle, beyond its free-space baseline, that signals
    contact on a strain-sensor observation, rad (its noise is ~0.02°)."""
    strain_window: int = 10
    """Strain-sensor samples averaged into one tip angle (at 500 Hz: 20 ms)."""
    strain_period: float = 0.01
    """Interval of the strain-only force estimate while the camera is off or stale, s."""
    strain_takeover_s: float = 0.1
    """The strain sensor alone drives the estimate once the newest camera frame is this old, s."""
    camera_angle_sigma: float = math.radians(0.6)
    """Standard deviation of the camera's tip angle per frame, rad (the markers 8 mm apart, each
    found to ~0.1 mm): it weights the camera/strain fusion and sets the force estimate's σ."""
    free_angle_sigma: float = math.radians(0.3)
    """Standard deviation of the predicted free angle, rad (map, play and lag errors): with the
    tip angle's, it sets the force estimate's σ."""
    pose_fusion: bool = False
    """Fuse the angle method's force with the tip-position estimate (``slave.estimation.pose_force``:
    the force along the same direction whose PRB equilibrium about the predicted free shape
    best explains where the camera sees the tip), by their correlated uncertainties. Off by
    default: on rendered frames it makes the estimate worse (``bench/sensing.py --slave
    estimation.pose_fusion=true``), because ``camera_angle_sigma`` overstates those frames'
    angle noise, so the position estimate gets too much weight, and the free tip position under
    a moving knob carries an offset that depends on the knob's direction (the sheath's play
    and slip, which the calibration file does not model). It helps on still presses seen by
    the noisier fast camera."""
    pose_free_position_sigma: float = 0.77 * MM
    """σ of the predicted free tip position per axis that the predicted free angle's error does
    not explain, m: measured on the default bench's calibration session, free-space frequency
    record (``bench/pose_free_error.py``; the session camera's noise included), in the
    position estimate's residual covariance."""
    pose_max_misfit: float = 16.0
    """Largest normalised misfit χ² (one degree of freedom) of a pose estimate that is used: a
    frame the model does not explain (4 σ) leaves the angle method alone, with the reason."""
    tissue_harmonics: int = 2
    """Fourier harmonics in the quasi-periodic tissue-motion model: a cardiac wall's second
    harmonic is a large share of its excursion, and a one-harmonic model reads its rate and
    phase off by the waveform's asymmetry (1 suits a sinusoidal bench wall best)."""
    tissue_freq_init_hz: float = 0.4
    """Initial frequency guess of the tissue motion, Hz."""
    tissue_freq_min_hz: float = 0.05
    tissue_freq_max_hz: float = 3.0
    tissue_meas_noise: float = 0.1 * MM
    """Tissue-position measurement noise (std), m."""
    tissue_freq_walk_hz: float = 0.02
    """Frequency random walk, Hz/√s."""
    tissue_amp_walk: float = 0.5 * MM
    """Random walk of the mean and the first harmonic's amplitude, m/√s."""
    tissue_harmonic_walk: float = 0.05 * MM
    """Random walk of the higher harmonics' coefficients, m/√s: the waveform's shape changes
    slowly; freer coefficients soak up a phase error the frequency should take (after a rate
    step a two-harmonic filter took 2.9 cycles at the first harmonic's walk, 1.9 at this)."""
    tissue_period_sd: float = 0.03
    """Relative σ of a direction-change full-period frequency measurement."""
    tissue_half_period_sd: float = 0.06
    """Relative σ of a half-period (peak to trough) frequency measurement."""
    tissue_relock_periods: int = 3
    """Re-lock: this many direction-change periods in a row that agree with one another
    (``tissue_relock_agree``) but all lie far from the filter's rate (``tissue_relock_share``)
    re-start the filter at their rate and phase."""
    tissue_relock_share: float = 0.25
    """Re-lock: a period's rate is far from the filter's when they differ by more than this share of it."""
    tissue_relock_agree: float = 0.3
    """Re-lock: the periods agree when their rates span less than this share of their mean (the
    heart's own variability spreads them: at 0.3 Hz with breathing-driven sinus arrhythmia of
    ±0.05 Hz, 0.15 never re-locked a filter wandering at half the rate)."""


@dataclass(frozen=True)
class SlaveConfig:
    """Everything the slave's core and loop need."""

    rate_hz: float = 500.0
    """Control-loop rate, Hz."""
    feedback: str = "measured"
    """Force feedback source: ``measured`` (force sensor) or ``estimated`` (from the tip shape)."""
    start_enabled: bool = False
    """Start enabled (mode hold) instead of waiting for an ``enable`` command."""
    limits: Limits = field(default_factory=Limits)
    force: ForceGains = field(default_factory=ForceGains)
    angle: AngleGains = field(default_factory=AngleGains)
    compensation: Compensation = field(default_factory=Compensation)
    estimation: Estimation = field(default_factory=Estimation)

    def __post_init__(self) -> None:
        _check_positive("rate_hz", self.rate_hz)
        if self.feedback not in ("measured", "estimated"):
            raise ValueError(f"feedback: expected 'measured' or 'estimated', got {self.feedback!r}")
        lim = self.limits
        if not (math.isfinite(lim.handle_min) and math.isfinite(lim.handle_max) and lim.handle_min < lim.handle_max):
            raise ValueError("limits.handle_min/handle_max: need finite handle_min < handle_max")
        for name in ("speed_max", "soft_force", "hard_force", "watchdog_timeout", "camera_timeout",
                     "force_sensor_timeout", "force_target_max"):
            _check_positive(f"limits.{name}", getattr(lim, name))
        if lim.hard_force <= lim.soft_force:
            raise ValueError("limits.hard_force must exceed limits.soft_force")
        if not lim.angle_min < lim.angle_max:
            raise ValueError("limits.angle_min must be below limits.angle_max")
        est = self.estimation
        if not (isinstance(est.tissue_relock_periods, int) and est.tissue_relock_periods >= 1):
            raise ValueError(f"estimation.tissue_relock_periods: expected an integer >= 1, got "
                             f"{est.tissue_relock_periods!r}")
        for name in ("tissue_relock_share", "tissue_relock_agree", "pose_max_misfit"):
            _check_positive(f"estimation.{name}", getattr(est, name))
        for name in ("tissue_harmonic_walk", "friction_stick_range", "pose_free_position_sigma"):
            v = getattr(est, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"estimation.{name}: expected a finite number >= 0, got {v!r}")
        comp = self.compensation
        if comp.ripple_signal not in ("auto", "indentation", "force"):
            raise ValueError(f"compensation.ripple_signal: expected 'auto', 'indentation' or 'force', "
                             f"got {comp.ripple_signal!r}")
        for name in ("speed_share", "min_speed_cap"):
            v = getattr(comp, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"compensation.{name}: expected a share in [0, 1], got {v!r}")
        hz, kp, ki = comp.gain_schedule_hz, comp.kp_schedule, comp.ki_schedule
        if not len(hz) == len(kp) == len(ki):
            raise ValueError(f"compensation.gain_schedule_hz, kp_schedule, ki_schedule: expected lists of one "
                             f"length, got {len(hz)}, {len(kp)}, {len(ki)}")
        if any(not (math.isfinite(f) and f > 0) for f in hz) or any(b <= a for a, b in zip(hz, hz[1:])):
            raise ValueError(f"compensation.gain_schedule_hz: expected increasing rates > 0 Hz, got {list(hz)!r}")
        for name, factors in (("kp_schedule", kp), ("ki_schedule", ki)):
            if any(not (math.isfinite(v) and v >= 0) for v in factors):
                raise ValueError(f"compensation.{name}: expected factors >= 0, got {list(factors)!r}")

    @property
    def period(self) -> float:
        """Nominal loop period, s."""
        return 1.0 / self.rate_hz

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready nested dict (SI units)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SlaveConfig":
        """Build from a nested dict as produced by ``to_dict``; unknown keys are a ValueError."""
        return _build(cls, data, "")


def with_overrides(cfg: SlaveConfig, overrides: Mapping[str, Any]) -> SlaveConfig:
    """A copy of ``cfg`` with dotted-key overrides applied (``{"limits.soft_force": 0.3}``)."""
    data = cfg.to_dict()
    for key, value in overrides.items():
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ValueError(f"unknown slave config key {key!r}")
            node = node[part]
        if parts[-1] not in node or isinstance(node[parts[-1]], dict):
            raise ValueError(f"unknown slave config key {key!r}")
        node[parts[-1]] = value
    return SlaveConfig.from_dict(data)


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")


def _build(cls: type, data: Mapping[str, Any], prefix: str) -> Any:
    if not isinstance(data, Mapping):
        raise ValueError(f"{prefix or 'slave config'}: expected an object")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in fields:
            raise ValueError(f"unknown slave config key {prefix + key!r}")
        f = fields[key]
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            kwargs[key] = _build(type(default), value, prefix + key + ".")
        else:
            kwargs[key] = _coerce(prefix + key, default, value)
    return cls(**kwargs)


def _coerce(name: str, default: Any, value: Any) -> Any:
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "on", "off", "1", "0"):
            return value.lower() in ("true", "on", "1")
        raise ValueError(f"{name}: expected a boolean, got {value!r}")
    if isinstance(default, int) and not isinstance(default, bool):
        try:
            out = int(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected an integer, got {value!r}") from None
        return out
    if isinstance(default, float):
        try:
            out = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a number, got {value!r}") from None
        if not math.isfinite(out):
            raise ValueError(f"{name}: expected a finite number, got {value!r}")
        return out
    if isinstance(default, tuple):
        try:
            out = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a list of numbers, got {value!r}") from None
        if not all(math.isfinite(v) for v in out):
            raise ValueError(f"{name}: expected finite numbers, got {value!r}")
        return out
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{name}: expected a string, got {value!r}")
        return value
    return value
