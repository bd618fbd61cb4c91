"""Safety layer: target checks, fault latching, force limits and the handle envelope.

Pure pieces the core composes each tick:

* ``check_target`` — the core's own last line of defence: a target that is not finite or out
  of range is never acted upon (the transport rejects these first).
* ``FaultLatch`` — faults stay set, with their reason, until an explicit reset whose causes
  have gone.
* ``force_backoff`` — above the soft force limit, the handle is pulled toward relaxed at a
  speed proportional to the excess; above the hard limit the caller relaxes the tip and
  latches a fault.
* ``limit_handle`` — the envelope every commanded handle position goes through: within
  [handle_min, handle_max] and moving no faster than speed_max.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from shared.contract.targets import Mode, ServoTarget
from slave.config import Limits

# Fault names (the keys of FaultLatch); the reason string carries the details.
ESTOP = "estop"
WATCHDOG = "watchdog"
MASTER_LOST = "master_lost"
CAMERA = "camera"
ACTUATOR = "actuator"
FORCE_SENSOR = "force_sensor"
STRAIN = "strain_sensor"
HARD_FORCE = "hard_force"
ESTIMATOR = "estimator"


def check_target(target: ServoTarget, limits: Limits) -> str | None:
    """Why ``target`` must not be acted upon, or None when it is acceptable.

    Units: HANDLE value in m, ANGLE in rad, FORCE in N; HOLD ignores the value.
    """
    if not isinstance(target, ServoTarget):
        return f"target: expected ServoTarget, got {type(target).__name__}"
    try:
        mode = Mode(target.mode)
    except ValueError:
        return f"target.mode: unknown mode {target.mode!r}"
    if not isinstance(target.stamp, (int, float)) or not math.isfinite(target.stamp):
        return "target.stamp: not a finite number"
    if not isinstance(target.motion_compensation, bool):
        return "target.motion_compensation: not a boolean"
    if mode is Mode.HOLD:
        return None
    value = target.value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"target.value: not a finite number ({value!r})"
    if mode is Mode.HANDLE and not limits.handle_min <= value <= limits.handle_max:
        return (f"target.value: handle {value * 1e3:.3f} mm outside "
                f"[{limits.handle_min * 1e3:.1f}, {limits.handle_max * 1e3:.1f}] mm")
    if mode is Mode.ANGLE and not limits.angle_min <= value <= limits.angle_max:
        return (f"target.value: angle {math.degrees(value):.2f} deg outside "
                f"[{math.degrees(limits.angle_min):.1f}, {math.degrees(limits.angle_max):.1f}] deg")
    if mode is Mode.FORCE and not 0.0 <= value <= limits.force_target_max:
        return f"target.value: force {value:.4f} N outside [0, {limits.force_target_max:.4f}] N"
    return None


class FaultLatch:
    """Named faults that stay set until ``reset`` (only those whose cause has gone clear)."""

    def __init__(self) -> None:
        self._faults: dict[str, str] = {}

    def set(self, name: str, reason: str) -> bool:
        """Latch ``name``; True when it was not already set (a new fault to report)."""
        if name in self._faults:
            return False
        self._faults[name] = reason
        return True

    def active(self) -> bool:
        return bool(self._faults)

    def __contains__(self, name: str) -> bool:
        return name in self._faults

    def names(self) -> list[str]:
        return sorted(self._faults)

    def reasons(self) -> dict[str, str]:
        return dict(self._faults)

    def reset(self, persisting: set[str]) -> tuple[list[str], list[str]]:
        """Clear every fault except those in ``persisting`` (cause still present).

        Returns (cleared, kept)."""
        cleared = [n for n in self._faults if n not in persisting]
        kept = [n for n in self._faults if n in persisting]
        for n in cleared:
            del self._faults[n]
        return cleared, kept


def force_backoff(force: float | None, limits: Limits) -> float:
    """Handle speed (m/s, ≥ 0) toward relaxed demanded by the soft force limit."""
    if force is None or not math.isfinite(force) or force <= limits.soft_force:
        return 0.0
    return min(limits.speed_max, limits.backoff_gain * (force - limits.soft_force))


def over_hard_limit(force: float | None, limits: Limits) -> bool:
    """True when the contact force (N) exceeds the hard limit."""
    return force is not None and math.isfinite(force) and force > limits.hard_force


@dataclass(frozen=True)
class HandleCommand:
    """What goes to the actuator this tick."""

    position: float
    """m, within the limits."""
    speed: float
    """m/s, ≤ speed_max."""


def limit_handle(desired: float, previous: float, dt: float, limits: Limits,
                 speed: float | None = None) -> HandleCommand:
    """Clamp a desired handle position into the envelope and rate-limit it from ``previous``.

    ``desired`` that is not finite keeps ``previous``. ``speed`` (m/s) can lower the rate
    limit below ``limits.speed_max``, never raise it.
    """
    v = limits.speed_max if speed is None else min(max(speed, 0.0), limits.speed_max)
    prev = min(max(previous, limits.handle_min), limits.handle_max) if math.isfinite(previous) else limits.handle_min
    if not math.isfinite(desired):
        desired = prev
    target = min(max(desired, limits.handle_min), limits.handle_max)
    step = v * max(dt, 0.0)
    pos = min(max(target, prev - step), prev + step)
    return HandleCommand(position=pos, speed=limits.speed_max)
