"""Kinematics of an emulated Zaber linear stage, in microsteps.

The protocol emulators (binary and ASCII) share this model: a carriage that moves toward
an absolute target with a trapezoidal velocity profile (speed and acceleration limits),
or at a constant velocity until it hits a travel end, or homes to position 0. Positions
are in microsteps as on the wire; ``microstep_m`` converts to metres for the force hook.

Time is passed in explicitly (``update(now)``, seconds on any monotonic clock), so the
model is deterministic under test and the I/O thread decides how often to step it.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from enum import Enum


class Motion(Enum):
    IDLE = "idle"
    MOVE = "move"          # toward an absolute target (move abs / move rel)
    VELOCITY = "velocity"  # constant speed until stopped or a limit
    STOPPING = "stopping"  # decelerating to rest
    HOMING = "homing"      # toward 0 at the home speed, then position := 0


@dataclass(frozen=True)
class StageSpec:
    """Mechanical description of the emulated stage."""

    microstep_m: float = 0.1905e-6
    """Carriage travel per microstep, m (a lead-screw stage at 64 microsteps/step)."""
    max_position: int = 133_333
    """Travel range, microsteps (≈ 25.4 mm at the default microstep)."""
    max_speed: float = 131_000.0
    """Hardware speed ceiling, microsteps/s (≈ 25 mm/s)."""
    default_speed: float = 52_500.0
    """Target speed at power-up, microsteps/s (≈ 10 mm/s)."""
    default_accel: float = 1_050_000.0
    """Acceleration at power-up, microsteps/s² (≈ 0.2 m/s²)."""
    home_speed: float = 52_500.0
    """Homing speed, microsteps/s."""
    start_position: int = 0
    """Position at power-up, microsteps."""

    def __post_init__(self) -> None:
        for name in ("microstep_m", "max_speed", "default_speed", "default_accel", "home_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"StageSpec.{name} must be finite and > 0, got {value!r}")
        if self.max_position <= 0:
            raise ValueError(f"StageSpec.max_position must be > 0, got {self.max_position!r}")
        if not 0 <= self.start_position <= self.max_position:
            raise ValueError(f"StageSpec.start_position must be within [0, max_position], got {self.start_position!r}")


T_SERIES_STAGE = StageSpec()
"""The bench's stage (both protocols in ``catheter-sim bench``): 0.1905 µm microsteps, ≈ 25 mm travel."""

X_SERIES_STAGE = StageSpec(microstep_m=0.047625e-6, max_position=530_000, max_speed=600_000.0,
                           default_speed=200_000.0, default_accel=4_000_000.0, home_speed=400_000.0)
"""A finer stage (0.047625 µm microsteps, ≈ 25 mm travel), to test another scale."""


class StageModel:
    """Thread-safe carriage kinematics. All positions in microsteps, speeds in microsteps/s."""

    _STEP_S = 1e-3  # integration sub-step; the profile is exact to within a_max·dt² per step

    def __init__(self, spec: StageSpec = StageSpec(), now: float = 0.0) -> None:
        self.spec = spec
        self._lock = threading.RLock()
        self._t = now
        self._x = float(spec.start_position)
        self._v = 0.0
        self._target = float(spec.start_position)
        self._vel_cmd = 0.0
        self._speed = spec.default_speed
        self._accel = spec.default_accel
        self._motion = Motion.IDLE
        self._homed = True
        self._limit_hit = False

    # -- settings -------------------------------------------------------------------
    @property
    def speed(self) -> float:
        """Target speed for moves, microsteps/s."""
        return self._speed

    def set_speed(self, speed: float) -> None:
        if not (math.isfinite(speed) and 0 < speed <= self.spec.max_speed):
            raise ValueError(f"speed must be in (0, {self.spec.max_speed}] microsteps/s, got {speed!r}")
        with self._lock:
            self._speed = float(speed)

    @property
    def accel(self) -> float:
        """Acceleration and deceleration limit, microsteps/s²."""
        return self._accel

    def set_accel(self, accel: float) -> None:
        if not (math.isfinite(accel) and accel > 0):
            raise ValueError(f"accel must be finite and > 0 microsteps/s², got {accel!r}")
        with self._lock:
            self._accel = float(accel)

    # -- state ----------------------------------------------------------------------
    @property
    def position(self) -> float:
        """Carriage position, microsteps (fractional; the wire rounds it)."""
        return self._x

    @property
    def position_m(self) -> float:
        """Carriage position, m."""
        return self._x * self.spec.microstep_m

    @property
    def velocity(self) -> float:
        return self._v

    @property
    def motion(self) -> Motion:
        return self._motion

    @property
    def busy(self) -> bool:
        return self._motion is not Motion.IDLE

    @property
    def homed(self) -> bool:
        return self._homed

    def lose_reference(self) -> None:
        """Forget the home reference (power-up without a retained position) until homed."""
        with self._lock:
            self._homed = False

    def take_limit_event(self) -> bool:
        """True once after a constant-speed move ran into a travel end."""
        with self._lock:
            hit, self._limit_hit = self._limit_hit, False
            return hit

    # -- commands -------------------------------------------------------------------
    def in_range(self, position: float) -> bool:
        return 0 <= position <= self.spec.max_position

    def move_absolute(self, target: float, now: float) -> None:
        if not self.in_range(target):
            raise ValueError(f"target {target!r} outside [0, {self.spec.max_position}] microsteps")
        with self._lock:
            self.update(now)
            self._target = float(target)
            self._motion = Motion.MOVE

    def move_relative(self, delta: float, now: float) -> None:
        with self._lock:
            self.update(now)
            self.move_absolute(round(self._x) + delta, now)

    def move_velocity(self, velocity: float, now: float) -> None:
        if not (math.isfinite(velocity) and abs(velocity) <= self.spec.max_speed):
            raise ValueError(f"velocity must be within ±{self.spec.max_speed} microsteps/s, got {velocity!r}")
        with self._lock:
            self.update(now)
            self._vel_cmd = float(velocity)
            self._motion = Motion.VELOCITY if velocity != 0 else Motion.STOPPING

    def stop(self, now: float) -> None:
        with self._lock:
            self.update(now)
            if self._motion is not Motion.IDLE:
                self._motion = Motion.STOPPING

    def set_position(self, position: float, now: float) -> None:
        """Redefine where the carriage is (Zaber "set current position"); stops motion."""
        if not self.in_range(position):
            raise ValueError(f"position {position!r} outside [0, {self.spec.max_position}] microsteps")
        with self._lock:
            self.update(now)
            self._x, self._v, self._target, self._motion = float(position), 0.0, float(position), Motion.IDLE

    def home(self, now: float) -> None:
        with self._lock:
            self.update(now)
            self._motion = Motion.HOMING

    # -- integration ----------------------------------------------------------------
    def update(self, now: float) -> None:
        """Advance the carriage to time ``now`` (s); earlier times are ignored."""
        with self._lock:
            while self._t < now and self._motion is not Motion.IDLE:
                dt = min(self._STEP_S, now - self._t)
                self._step(dt)
                self._t += dt
            self._t = max(self._t, now)

    def _step(self, dt: float) -> None:
        a = self._accel
        if self._motion is Motion.MOVE or self._motion is Motion.HOMING:
            target = -1.0 if self._motion is Motion.HOMING else self._target
            vmax = self.spec.home_speed if self._motion is Motion.HOMING else self._speed
            err = target - self._x
            # fastest speed from which we can still brake to rest at the target
            v_des = math.copysign(min(vmax, math.sqrt(2.0 * a * abs(err))), err)
        elif self._motion is Motion.VELOCITY:
            v_des = self._vel_cmd
        else:  # STOPPING
            v_des = 0.0
        dv = max(-a * dt, min(a * dt, v_des - self._v))
        v_new = self._v + dv
        x_new = self._x + 0.5 * (self._v + v_new) * dt
        self._v = v_new
        if self._motion is Motion.MOVE:
            if (x_new - self._target) * (self._x - self._target) <= 0 or abs(x_new - self._target) < 0.5 and abs(v_new) < a * dt:
                x_new, self._v, self._motion = self._target, 0.0, Motion.IDLE
        elif self._motion is Motion.HOMING and x_new <= 0.0:
            x_new, self._v, self._motion, self._homed = 0.0, 0.0, Motion.IDLE, True
        elif self._motion is Motion.STOPPING and self._v == 0.0:
            self._motion = Motion.IDLE
        # travel ends are hard limits for every kind of motion
        if x_new < 0.0 or x_new > self.spec.max_position:
            x_new = min(max(x_new, 0.0), float(self.spec.max_position))
            if self._motion is Motion.VELOCITY:
                self._limit_hit = True
            self._v, self._motion = 0.0, Motion.IDLE
        self._x = x_new
