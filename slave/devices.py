"""Device interfaces the slave talks to.

The slave's loop only sees these small interfaces. Hardware drivers (``slave.drivers``)
implement them over real protocols; the simulator (``sim``) implements them in-process
on its ground-truth bench. The data types they deliver (and the camera's frame interface) are
in :mod:`shared.devices`, shared with the plant; they are re-exported here. Units are SI, frames
as in the design (planar bending frame, origin at the sheath exit, x along the sheath, y toward
the bending side).

Every ``stamp`` is on the clock the slave passes in (``time.monotonic()`` on hardware,
simulated time in scenarios), and says when the value was *sensed*, not when it was read.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

from shared.analog import AnalogSample
from shared.devices import DeviceError, Frame, FrameSource, StageState, TipObservation, Wrench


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


@runtime_checkable
class TipTracker(Protocol):
    """Camera + vision: tip pose (and tissue position) at camera rate."""

    def latest(self) -> TipObservation | None:
        """Newest observation, or None when no frame has been processed yet or a marker
        is lost; raises DeviceError when the camera is gone."""
        ...

    def close(self) -> None: ...


__all__ = ["Actuator", "AnalogSource", "ForceSensor", "TipTracker", "DeviceError", "Frame", "FrameSource", "StageState",
           "TipObservation", "Wrench"]


@runtime_checkable
class AnalogSource(Protocol):
    """Analog voltages with named ``channels`` (the optical strain sensor's fibres, V):
    a serial ADC or a DAQ card (``slave.drivers.analog``), or the simulator's twin."""

    channels: tuple[str, ...]

    def read(self) -> AnalogSample | None:
        """Newest sample, or None when none has arrived yet; raises DeviceError on failure."""
        ...

    def close(self) -> None: ...
