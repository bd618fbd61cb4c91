"""Device data types: what the bench's devices deliver, shared by the slave and the plant.

The slave's drivers (``slave.drivers``) and the simulated bench (``sim``) both produce these
values, so they live here, apart from either process; the device *interfaces* the slave's loop
calls are in :mod:`slave.devices`, apart from :class:`FrameSource`, the camera interface, which
both the camera driver and the simulated camera implement. Units are SI, frames as in the design
(planar bending frame, origin at the sheath exit, x along the sheath, y toward the bending side).

Every ``stamp`` is on the clock the consumer uses (``time.monotonic()`` on hardware, simulated
time in scenarios), and says when the value was *sensed*, not when it was read.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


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
    tissue_reason: str | None = None
    """Why ``tissue`` is None (the tissue marker is not visible, ...); None when it is known."""


@dataclass(frozen=True)
class Frame:
    """One camera frame."""

    image: np.ndarray = field(compare=False)
    """BGR, uint8, H×W×3."""
    stamp: float
    """When it was exposed, s."""
    index: int
    """Counts frames delivered since the camera was created (increasing)."""


@runtime_checkable
class FrameSource(Protocol):
    """A camera: the newest delivered frame. Implemented by ``slave.drivers.camera.Camera``
    (OpenCV capture) and by the simulated bench's camera (rendered frames)."""

    def latest(self) -> Frame | None:
        """Newest delivered frame, or None when none has arrived yet; raises DeviceError when
        the camera is gone or its newest frame is stale."""
        ...

    def close(self) -> None: ...


__all__ = ["DeviceError", "StageState", "Wrench", "TipObservation", "Frame", "FrameSource"]
