"""Small scripted devices for the slave-core and safety tests (no test functions here).

They implement ``slave.devices`` interfaces with explicit, controllable behaviour: the
actuator follows its command at a speed limit (and records every command), the tracker
returns what the test sets, the force sensor returns a settable force. Failures are switched
on by attributes so each fault path is driven deliberately.
"""
from __future__ import annotations

import math

from shared.contract.targets import Command, CommandKind, Mode, ServoTarget
from slave.devices import DeviceError, StageState, TipObservation, Wrench


class ScriptedActuator:
    """Moves toward the commanded position at min(commanded speed, its own limit)."""

    def __init__(self, position: float = 0.005, own_speed: float = 0.05) -> None:
        self.position = position
        self.own_speed = own_speed
        self.commands: list[tuple[float, float]] = []
        self.stops = 0
        self.fail_read = False
        self.fail_command = False
        self._goal = position
        self._speed = 0.0
        self._t: float | None = None

    def advance(self, t: float) -> None:
        if self._t is not None:
            step = min(self._speed, self.own_speed) * (t - self._t)
            d = self._goal - self.position
            self.position += max(-step, min(step, d))
        self._t = t

    def read(self) -> StageState:
        if self.fail_read:
            raise DeviceError("stage: no reply within 50 ms")
        return StageState(position=self.position, moving=abs(self._goal - self.position) > 1e-9,
                          stamp=self._t or 0.0)

    def command(self, position: float, speed: float) -> None:
        if self.fail_command:
            raise DeviceError("stage: write failed")
        self.commands.append((position, speed))
        self._goal, self._speed = position, speed

    def stop(self) -> None:
        self.stops += 1
        self._goal = self.position

    def close(self) -> None:
        pass


class ScriptedTracker:
    """Returns a fresh observation at 30 fps of ``angle`` (rad), unless frozen or failing."""

    def __init__(self, angle: float = 0.5, fps: float = 30.0) -> None:
        self.angle = angle
        self.tissue: float | None = None
        self.fps = fps
        self.frozen = False
        self.fail = False
        self.lost = False
        self._obs: TipObservation | None = None
        self._next = 0.0

    def advance(self, t: float) -> None:
        if not self.frozen and t >= self._next:
            self._obs = TipObservation(tip=(0.04, 0.02, self.angle), stamp=t, tissue=self.tissue)
            self._next = t + 1.0 / self.fps

    def latest(self) -> TipObservation | None:
        if self.fail:
            raise DeviceError("camera: device unplugged")
        if self.lost:
            return None
        return self._obs

    def close(self) -> None:
        pass


class ScriptedForceSensor:
    """Returns a planar force of ``force`` N along -y, stamped at the last advance."""

    def __init__(self, force: float = 0.0) -> None:
        self.force = force
        self.fail = False
        self._t = 0.0

    def advance(self, t: float) -> None:
        self._t = t

    def read(self) -> Wrench | None:
        if self.fail:
            raise DeviceError("netft: no RDT packet for 100 ms")
        return Wrench(fx=0.0, fy=-self.force, fz=0.0, stamp=self._t)

    def bias(self) -> None:
        pass

    def close(self) -> None:
        pass


class Bench:
    """Scripted devices + a core, stepped at the core's rate."""

    def __init__(self, core_factory, **kw) -> None:
        self.actuator = ScriptedActuator(**kw.pop("actuator", {}))
        self.tracker = ScriptedTracker()
        self.sensor = ScriptedForceSensor()
        self.core = core_factory(self.actuator, self.tracker, self.sensor)
        self.t = 0.0
        self.seq = 0
        self.cseq = 0
        self.dt = self.core.config.period

    def step(self, target: tuple[Mode, float] | None = None, comp: bool = False):
        self.t += self.dt
        for dev in (self.actuator, self.tracker, self.sensor):
            dev.advance(self.t)
        if target is not None:
            self.send(*target, comp=comp)
        return self.core.tick(self.t)

    def send(self, mode: Mode, value: float, comp: bool = False) -> bool:
        self.seq += 1
        return self.core.submit_target(ServoTarget(mode, value, comp, self.seq, self.t), self.t)

    def command(self, kind: CommandKind) -> None:
        self.cseq += 1
        self.core.submit_command(Command(kind, self.cseq, self.t), self.t)

    def run(self, seconds: float, target: tuple[Mode, float] | None = None, comp: bool = False):
        state = None
        for _ in range(int(round(seconds / self.dt))):
            state = self.step(target, comp)
        return state


def nan() -> float:
    return math.nan
