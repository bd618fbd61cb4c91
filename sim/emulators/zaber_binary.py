"""Zaber Binary protocol (T-Series, firmware 5.xx) device emulator.

Wire format: 6-byte messages ``device, command, data`` with ``data`` a little-endian
signed 32-bit integer; 9600 baud 8N1 on hardware. Device 0 addresses every device; the
reply always carries the device's own number. Moves reply when they *finish* (with the
final position); a move pre-empted by another move or a stop gets no reply of its own.
Rejected commands answer with command 255 and an error code (the code is the number of
the command whose data was invalid, or 64 for an unknown command).

Unit conversions (T-Series): speed = data × 9.375 microsteps/s, acceleration =
data × 11250 microsteps/s², valid data 0 ≤ d ≤ 512·R − 1 with R = 64 microsteps/step.

Bytes that never complete a message (a gap longer than ``packet_timeout_s`` inside a
packet) are dropped, so garbage on the line costs at most one packet and the next
command is framed correctly again.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

from sim.emulators.stage import Motion, StageModel, StageSpec

PACKET = struct.Struct("<BBi")

# command numbers (T-Series binary)
RESET, HOME = 0, 1
MOVE_ABSOLUTE, MOVE_RELATIVE, MOVE_AT_CONSTANT_SPEED, STOP = 20, 21, 22, 23
RESTORE_SETTINGS, SET_MICROSTEP_RESOLUTION, SET_DEVICE_MODE, SET_HOME_SPEED = 36, 37, 40, 41
SET_TARGET_SPEED, SET_ACCELERATION, SET_MAXIMUM_POSITION, SET_CURRENT_POSITION = 42, 43, 44, 45
RETURN_DEVICE_ID, RETURN_FIRMWARE_VERSION, RETURN_SETTING, RETURN_STATUS = 50, 51, 53, 54
ECHO_DATA, RETURN_CURRENT_POSITION = 55, 60
LIMIT_ACTIVE = 9  # reply-only: a constant-speed move ran into a travel end
ERROR = 255

# error codes (data of an ERROR reply)
ERR_CANNOT_HOME = 1
ERR_COMMAND_INVALID = 64
ERR_SETTING_INVALID = 53

SPEED_UNIT = 9.375     # microsteps/s per unit of speed data
ACCEL_UNIT = 11250.0   # microsteps/s² per unit of acceleration data
RESOLUTION = 64        # microsteps/step
DATA_MAX = 512 * RESOLUTION - 1

# Return Status values
STATUS = {Motion.IDLE: 0, Motion.HOMING: 1, Motion.MOVE: 20, Motion.VELOCITY: 22, Motion.STOPPING: 23}


def encode(device: int, command: int, data: int) -> bytes:
    """One 6-byte binary message."""
    return PACKET.pack(device & 0xFF, command & 0xFF, int(data))


def decode(packet: bytes) -> tuple[int, int, int]:
    """(device, command, data) of one 6-byte message."""
    return PACKET.unpack(packet)


@dataclass
class BinaryStats:
    """What arrived on the wire; tests read it to check a driver's traffic."""

    packets: int = 0
    dropped_bytes: int = 0
    errors_sent: int = 0
    by_command: dict[int, int] = field(default_factory=dict)


class ZaberBinaryDevice:
    """Protocol handler for one T-Series device on the chain (see :class:`SerialEmulator`)."""

    def __init__(self, stage: StageModel | None = None, number: int = 1,
                 device_id: int = 0, firmware_version: int = 523, packet_timeout_s: float = 0.05) -> None:
        if not 1 <= number <= 254:
            raise ValueError(f"device number must be 1..254, got {number!r}")
        self.stage = stage if stage is not None else StageModel(StageSpec())
        self.number = number
        self.device_id = device_id
        self.firmware_version = firmware_version
        self.packet_timeout_s = packet_timeout_s
        self.stats = BinaryStats()
        self._buf = b""
        self._last_rx = 0.0
        self._pending: int | None = None  # command whose completion reply is owed
        self._device_mode = 0
        self._speed_data = self._to_speed_data(self.stage.speed)
        self._accel_data = max(1, round(self.stage.accel / ACCEL_UNIT))
        self._home_speed_data = self._to_speed_data(self.stage.spec.home_speed)
        self._max_position = self.stage.spec.max_position
        self.stage.set_accel(self._accel_data * ACCEL_UNIT)

    @staticmethod
    def _to_speed_data(speed: float) -> int:
        return max(1, min(DATA_MAX, round(speed / SPEED_UNIT)))

    # -- framing --------------------------------------------------------------------
    def feed(self, data: bytes, now: float) -> list[bytes]:
        if self._buf and now - self._last_rx > self.packet_timeout_s:
            self.stats.dropped_bytes += len(self._buf)
            self._buf = b""
        self._last_rx = now
        self._buf += data
        replies: list[bytes] = []
        while len(self._buf) >= PACKET.size:
            packet, self._buf = self._buf[:PACKET.size], self._buf[PACKET.size:]
            replies += self._handle(*decode(packet), now)
        return replies

    def poll(self, now: float) -> list[bytes]:
        if self._buf and now - self._last_rx > self.packet_timeout_s:
            self.stats.dropped_bytes += len(self._buf)
            self._buf = b""
        self.stage.update(now)
        replies: list[bytes] = []
        if self.stage.take_limit_event():
            replies.append(self._reply(LIMIT_ACTIVE, self._pos()))
        if self._pending is not None and not self.stage.busy:
            replies.append(self._reply(self._pending, self._pos() if self._pending != HOME else 0))
            self._pending = None
        return replies

    # -- commands -------------------------------------------------------------------
    def _pos(self) -> int:
        return round(self.stage.position)

    def _reply(self, command: int, data: int) -> bytes:
        return encode(self.number, command, data)

    def _error(self, code: int) -> list[bytes]:
        self.stats.errors_sent += 1
        return [self._reply(ERROR, code)]

    def _handle(self, device: int, command: int, data: int, now: float) -> list[bytes]:
        if device not in (0, self.number):
            return []  # addressed to another device on the chain
        self.stats.packets += 1
        self.stats.by_command[command] = self.stats.by_command.get(command, 0) + 1
        stage = self.stage
        stage.update(now)
        if command == RESET:  # like a power cycle: motion stops, settings return to power-up values
            stage.stop(now)
            self._pending = None
            self._handle(device, RESTORE_SETTINGS, 0, now)
            return []
        if command == HOME:
            stage.home(now)
            self._pending = HOME
            return []
        if command in (MOVE_ABSOLUTE, MOVE_RELATIVE):
            target = data if command == MOVE_ABSOLUTE else self._pos() + data
            if not 0 <= target <= self._max_position:
                return self._error(command)
            stage.move_absolute(target, now)
            self._pending = command  # pre-empts any earlier move's reply
            return []
        if command == MOVE_AT_CONSTANT_SPEED:
            if abs(data) > DATA_MAX:
                return self._error(command)
            stage.move_velocity(max(-stage.spec.max_speed, min(stage.spec.max_speed, data * SPEED_UNIT)), now)
            self._pending = None
            return [self._reply(command, data)]
        if command == STOP:
            stage.stop(now)
            self._pending = STOP
            return []
        if command == RESTORE_SETTINGS:
            self._speed_data = self._to_speed_data(stage.spec.default_speed)
            stage.set_speed(min(stage.spec.max_speed, self._speed_data * SPEED_UNIT))
            self._accel_data = max(1, round(stage.spec.default_accel / ACCEL_UNIT))
            stage.set_accel(self._accel_data * ACCEL_UNIT)
            self._max_position = stage.spec.max_position
            return [self._reply(command, 0)]
        if command == SET_MICROSTEP_RESOLUTION:
            # only the factory resolution is emulated (changing it would rescale every setting)
            return [self._reply(command, data)] if data == RESOLUTION else self._error(command)
        if command == SET_DEVICE_MODE:
            self._device_mode = data
            return [self._reply(command, data)]
        if command == SET_HOME_SPEED:
            if not 1 <= data <= DATA_MAX:
                return self._error(command)
            self._home_speed_data = data
            return [self._reply(command, data)]
        if command == SET_TARGET_SPEED:
            if not 1 <= data <= DATA_MAX:
                return self._error(command)
            self._speed_data = data
            stage.set_speed(min(stage.spec.max_speed, data * SPEED_UNIT))
            return [self._reply(command, data)]
        if command == SET_ACCELERATION:
            if not 0 <= data <= DATA_MAX:
                return self._error(command)
            self._accel_data = data
            stage.set_accel((data if data else DATA_MAX) * ACCEL_UNIT)  # 0 means "no ramp"
            return [self._reply(command, data)]
        if command == SET_MAXIMUM_POSITION:
            if not 1 <= data <= stage.spec.max_position:
                return self._error(command)
            self._max_position = data
            return [self._reply(command, data)]
        if command == SET_CURRENT_POSITION:
            if not 0 <= data <= self._max_position:
                return self._error(command)
            stage.set_position(data, now)
            self._pending = None
            return [self._reply(command, data)]
        if command == RETURN_SETTING:
            value = self._setting(data)
            return self._error(ERR_SETTING_INVALID) if value is None else [self._reply(data, value)]
        if command in (RETURN_DEVICE_ID, RETURN_FIRMWARE_VERSION, RETURN_STATUS, RETURN_CURRENT_POSITION):
            value = self._setting(command)
            assert value is not None
            return [self._reply(command, value)]
        if command == ECHO_DATA:
            return [self._reply(command, data)]
        return self._error(ERR_COMMAND_INVALID)

    def _setting(self, command: int) -> int | None:
        values = {
            SET_MICROSTEP_RESOLUTION: RESOLUTION,
            SET_DEVICE_MODE: self._device_mode,
            SET_HOME_SPEED: self._home_speed_data,
            SET_TARGET_SPEED: self._speed_data,
            SET_ACCELERATION: self._accel_data,
            SET_MAXIMUM_POSITION: self._max_position,
            SET_CURRENT_POSITION: self._pos(),
            RETURN_DEVICE_ID: self.device_id,
            RETURN_FIRMWARE_VERSION: self.firmware_version,
            RETURN_STATUS: STATUS[self.stage.motion],
            RETURN_CURRENT_POSITION: self._pos(),
        }
        return values.get(command)
