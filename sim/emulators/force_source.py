"""Where the emulated force sensor's wrench comes from.

A :class:`ForceSource` maps time to a wrench (Fx, Fy, Fz in N; Tx, Ty, Tz in N·m) in
the sensor's frame, which on this bench is the catheter's planar frame (x along the
sheath, y toward the bending side). Three sources:

* :class:`ConstantWrench` — a fixed load (tests, bias checks);
* :class:`SpringWall` — a linear spring engaged once the emulated stage passes a wall
  position: the stand-in when no simulated bench is available;
* :class:`WorldWrench` — the simulated bench (``sim.world.World``) driven by the
  emulated stage: the handle follows the stage, the wrench is what the World's own
  force sensor reads.
"""
from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from sim.emulators.stage import StageModel


class ForceSource(Protocol):
    def wrench(self, t: float) -> Sequence[float]:
        """(Fx, Fy, Fz, Tx, Ty, Tz) at time ``t`` (s, the emulator's clock): N and N·m."""
        ...


class ConstantWrench:
    """A fixed wrench; ``values`` may be replaced at any time."""

    def __init__(self, values: Sequence[float] = (0.0,) * 6) -> None:
        self.values = tuple(float(v) for v in values)
        if len(self.values) != 6:
            raise ValueError(f"values must have 6 components, got {len(self.values)}")

    def wrench(self, t: float) -> Sequence[float]:
        return self.values


class SpringWall:
    """Force of a spring wall the handle-driven tip presses into.

    Force magnitude = ``stiffness`` (N/m) × penetration of the stage past ``wall_m`` (m),
    along the unit vector ``direction`` (sensor frame), plus Gaussian noise of standard
    deviation ``noise_n`` (N) per axis. Torques are zero.
    """

    def __init__(self, stage: StageModel, wall_m: float = 0.012, stiffness: float = 20.0,
                 direction: Sequence[float] = (0.0, -1.0, 0.0), noise_n: float = 0.0, seed: int | None = 0) -> None:
        if not (math.isfinite(wall_m) and math.isfinite(stiffness) and stiffness >= 0):
            raise ValueError(f"wall_m and stiffness must be finite (stiffness >= 0), got {wall_m!r}, {stiffness!r}")
        d = np.asarray(direction, dtype=float)
        if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
            raise ValueError(f"direction must be a non-zero 3-vector, got {direction!r}")
        if not (math.isfinite(noise_n) and noise_n >= 0):
            raise ValueError(f"noise_n must be finite and >= 0, got {noise_n!r}")
        self.stage = stage
        self.wall_m = wall_m
        self.stiffness = stiffness
        self.direction = d / np.linalg.norm(d)
        self.noise_n = noise_n
        self._rng = np.random.default_rng(seed)

    def force_n(self, position_m: float) -> np.ndarray:
        """Noise-free force (3-vector, N) at stage position ``position_m`` (m)."""
        return self.stiffness * max(0.0, position_m - self.wall_m) * self.direction

    def wrench(self, t: float) -> Sequence[float]:
        self.stage.update(t)
        f = self.force_n(self.stage.position_m)
        if self.noise_n:
            f = f + self._rng.normal(0.0, self.noise_n, 3)
        return (*f.tolist(), 0.0, 0.0, 0.0)


IDLE_AFTER_S = 0.5
"""The World's :meth:`WorldWrench.follow` thread stops advancing it this long after the last read, s."""


class WorldWrench:
    """The simulated bench behind the emulated devices.

    :meth:`sync` moves the World's handle rigidly with the emulated stage's carriage (offset by
    ``handle_offset_m``) and advances the World to the elapsed time; every device backed by the
    World (the force box here, the camera stream beside it) syncs it under :attr:`lock` before
    reading it. The wrench is the World force sensor's latest reading (planar fx, fy, fz and tz).

    :meth:`follow` gives the World a thread of its own that keeps it in step with the clock
    while a device reads it (:meth:`touch`; idle otherwise, caught up on the next read); the force
    box then streams the latest reading without advancing the World itself, so that a slow
    physics step shows as a lagging reading, not as a gap in the record stream, as on a real bench
    (a sensor streams whatever the mechanics do).
    """

    def __init__(self, world: Any, stage: StageModel, handle_offset_m: float = 0.0) -> None:
        self.world = world
        self.stage = stage
        self.handle_offset_m = handle_offset_m
        self._t0: float | None = None
        self.lock = threading.RLock()
        self._last: Sequence[float] = (0.0,) * 6
        self._follower: threading.Thread | None = None
        self._stop = threading.Event()
        self._wanted = threading.Event()
        self._read_at = -math.inf

    def sync(self, t: float, lead: float = 0.0) -> None:
        """Bring the World to time ``t`` (s, the emulators' clock), its handle on the stage; with
        ``lead`` > 0 only when it lags ``t`` by more than ``lead`` (s)."""
        with self.lock:
            if self._t0 is None:
                self._t0 = t - float(self.world.t)
            sim_t = t - self._t0
            if sim_t - self.world.t <= lead:
                return
            self.stage.update(t)
            self.world.drive_stage(self.stage.position_m + self.handle_offset_m)  # the knob rides the carriage
            self.world.advance(sim_t)

    def _read(self) -> Sequence[float]:
        sample = self.world.force_sensor.read()
        if sample is not None:
            self._last = (sample.fx, sample.fy, sample.fz, 0.0, 0.0, sample.tz)
        return self._last

    def touch(self, t: float) -> None:
        """A device reads the World at ``t`` (s, the emulators' clock): the :meth:`follow` thread
        keeps it in step for ``IDLE_AFTER_S`` more."""
        self._read_at = t
        self._wanted.set()

    def wrench(self, t: float) -> Sequence[float]:
        if self._follower is not None:
            self.touch(t)
            return self._last
        with self.lock:
            self.sync(t)
            return self._read()

    def follow(self, clock: Callable[[], float], period_s: float = 1e-3) -> None:
        """Advance the World on ``clock`` every ``period_s`` s in a thread of its own, until :meth:`close`."""
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        if self._follower is not None:
            return

        def run() -> None:
            while not self._stop.wait(period_s):
                if clock() - self._read_at > IDLE_AFTER_S:  # nobody reads: no physics until someone does
                    self._wanted.clear()
                    self._wanted.wait(0.5)
                    continue
                with self.lock:
                    self.sync(clock())
                    self._read()

        with self.lock:
            self.sync(clock())
            self._read()
        self._follower = threading.Thread(target=run, name="world-physics", daemon=True)
        self._follower.start()

    def close(self) -> None:
        """Stop the :meth:`follow` thread (if any)."""
        self._stop.set()
        self._wanted.set()
        if self._follower is not None:
            self._follower.join(timeout=2.0)
