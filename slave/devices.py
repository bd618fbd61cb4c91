"""Device interfaces the slave talks to.

The slave's loop only sees these small interfaces. Hardware drivers (``slave.drivers``)
implement them over real protocols; the simulator (``sim``) implements them in-process
on its ground-truth bench. Units are SI, frames as in DESIGN.md (planar bending frame,
origin at the sheath exit, x along the sheath, y toward the bending side).

Every ``stamp`` is on the clock the slave passes in (``time.monotonic()`` on hardware,
simulated time in scenarios), and says when the value was *sensed*, not when it was read.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from shared.analog import AnalogSample


class DeviceError(RuntimeError):
    """A device failed (timeout, protocol error, lost connection). The slave goes to safe hold."""


@dataclass(frozen=True)
class StageState:
    """Handle actuator state."""

    position: float
    """Handle (knob) displacement, m, 0 = relaxed."""
    moving: bool
    stamp: float
    fault: str | None = None


@runtime_checkable
class Actuator(Protocol):
    """Linear stage on the handle knob."""

    def read(self) -> StageState:
        """Latest known state; raises DeviceError when the device is gone."""
        ...

    def command(self, position: float, speed: float) -> None:
        """Move toward an absolute handle position (m) at no more than ``speed`` (m/s).

        Streamed: called every loop tick; the driver decides what to send on the wire.
        """
        ...

    def stop(self) -> None:
        """Stop now (decelerate at the configured limit)."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Wrench:
    """Force/torque sample in the catheter's planar frame (N, N·m)."""

    fx: float
    fy: float
    fz: float
    stamp: float
    tz: float = 0.0

    @property
    def planar_magnitude(self) -> float:
        """|(fx, fy)|, N."""
        return float(np.hypot(self.fx, self.fy))


@runtime_checkable
class ForceSensor(Protocol):
    """Bench-only force sensor under the tissue (ground truth for the controller tests)."""

    def read(self) -> Wrench | None:
        """Newest sample, or None when none has arrived yet; raises DeviceError on failure."""
        ...

    def bias(self) -> None:
        """Zero the sensor with the current load (RDT bias)."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class TipObservation:
    """What the camera path yields for one frame."""

    tip: tuple[float, float, float]
    """Tip pose [x (m), y (m), phi (rad)] of the rigid ablation tip, base frame."""
    stamp: float
    """Exposure time of the frame (s)."""
    tissue: float | None = None
    """Tissue surface position along its motion axis (m), when the camera sees it."""
    shape: np.ndarray | None = field(default=None, compare=False)
    """Centerline points (N×2, m), when extracted."""


@runtime_checkable
class TipTracker(Protocol):
    """Camera + vision: tip pose (and tissue position) at camera rate."""

    def latest(self) -> TipObservation | None:
        """Newest observation, or None when no frame has been processed yet or a marker
        is lost; raises DeviceError when the camera is gone."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class AnalogSource(Protocol):
    """Analog voltages with named ``channels`` (the optical strain sensor's fibres, V):
    a serial ADC or a DAQ card (``slave.drivers.analog``), or the simulator's twin."""

    channels: tuple[str, ...]

    def read(self) -> AnalogSample | None:
        """Newest sample, or None when none has arrived yet; raises DeviceError on failure."""
        ...

    def close(self) -> None: ...
