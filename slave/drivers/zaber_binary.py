"""Zaber T-Series stage over the Binary protocol (pyserial), as a ``slave.devices.Actuator``.

Wire: 6-byte messages ``device, command, int32 little-endian data``, 9600 baud 8N1.
Speeds go out as ``data = microsteps/s ÷ 9.375`` and accelerations as
``data = microsteps/s² ÷ 11250`` (T-Series units). The binary protocol has no message
ids, so replies are matched by command number; a move replies only when it finishes
(a pre-empted move never replies), which is how ``moving`` is known without extra
traffic. Error replies (command 255) become a :class:`~slave.devices.DeviceError` on the
next ``read()`` naming the error code.

Streaming, polling, timeouts and reconnection: see :mod:`slave.drivers.stage`.
"""
from __future__ import annotations

import struct
import time

import serial

from slave.devices import DeviceError
from slave.drivers.stage import DeviceTimeout, StageConfig, StreamingStage

PACKET = struct.Struct("<BBi")
HOME, MOVE_ABSOLUTE, STOP, SET_TARGET_SPEED, SET_ACCELERATION = 1, 20, 23, 42, 43
ECHO_DATA, RETURN_CURRENT_POSITION, ERROR = 55, 60, 255
MOVE_REPLIES = (HOME, MOVE_ABSOLUTE, 21, STOP, 18)
SPEED_UNIT, ACCEL_UNIT, DATA_MAX = 9.375, 11250.0, 512 * 64 - 1

ERROR_NAMES = {
    1: "cannot home", 2: "device number invalid", 14: "supply voltage low", 15: "supply voltage high",
    18: "stored position invalid", 20: "absolute position invalid", 21: "relative position invalid",
    22: "velocity invalid", 36: "peripheral id invalid", 37: "resolution invalid", 38: "run current invalid",
    39: "hold current invalid", 40: "mode invalid", 41: "home speed invalid", 42: "speed invalid",
    43: "acceleration invalid", 44: "maximum position invalid", 45: "current position invalid",
    46: "maximum relative move invalid", 47: "offset invalid", 48: "alias invalid", 53: "setting invalid",
    64: "command invalid", 65: "park state invalid", 255: "busy",
}
PACKET_GAP_S = 0.05  # bytes older than this without completing a packet are line noise


class ZaberBinaryStage(StreamingStage):
    """T-Series stage; ``config.baud`` defaults to the factory 9600."""

    def __init__(self, config: StageConfig, connect_timeout: float | None = None) -> None:
        self._serial: serial.Serial | None = None
        self._buf = b""
        self._buf_t = 0.0
        self._moving = False
        self._last_move_target: int | None = None
        self.bytes_sent = 0
        super().__init__(config, connect_timeout)

    # -- wire -------------------------------------------------------------------------
    def _write(self, command: int, data: int) -> None:
        assert self._serial is not None
        packet = PACKET.pack(self.config.device, command, int(data))
        self._serial.write(packet)
        self.bytes_sent += len(packet)

    def _read_packet(self, deadline: float) -> tuple[int, int, int] | None:
        assert self._serial is not None
        while True:
            now = time.monotonic()
            if self._buf and now - self._buf_t > PACKET_GAP_S:
                self._buf = b""  # an incomplete packet that stopped: drop it, resynchronise
            if len(self._buf) >= PACKET.size:
                packet, self._buf = self._buf[:PACKET.size], self._buf[PACKET.size:]
                return PACKET.unpack(packet)
            if now >= deadline:
                return None
            chunk = self._serial.read(PACKET.size - len(self._buf))
            if chunk:
                if not self._buf:
                    self._buf_t = time.monotonic()
                self._buf += chunk

    def _request(self, command: int, data: int = 0) -> int:
        """Send and wait for the reply carrying the same command number; returns its data."""
        self._write(command, data)
        deadline = time.monotonic() + self.config.timeout
        while True:
            packet = self._read_packet(deadline)
            if packet is None:
                raise DeviceTimeout(f"no reply to binary command {command} within {self.config.timeout} s")
            device, reply_command, reply_data = packet
            if device != self.config.device:
                continue
            if reply_command == command:
                return reply_data
            self._handle_unsolicited(reply_command, reply_data, during=command)

    def _handle_unsolicited(self, command: int, data: int, during: int) -> None:
        if command == ERROR:
            self._report_error(f"device {self.config.device} rejected a command: error {data} "
                               f"({ERROR_NAMES.get(data, 'unknown error')})")
            if data == MOVE_ABSOLUTE:
                self._moving = False
        elif command in MOVE_REPLIES:
            if command != MOVE_ABSOLUTE or data == self._last_move_target:
                self._moving = False  # the newest move (or the stop) finished

    # -- StreamingStage hooks -----------------------------------------------------------
    def _connect(self) -> None:
        cfg = self.config
        self._open_port(read_timeout=0.005)
        self._buf = b""
        if self._request(ECHO_DATA, 0x5A17) != 0x5A17:
            raise DeviceError("echo check failed: another protocol on this port?")
        accel = max(1, min(DATA_MAX, round(cfg.accel / cfg.microstep_m / ACCEL_UNIT)))
        if self._request(SET_ACCELERATION, accel) != accel:
            raise DeviceError(f"device refused acceleration data {accel}")
        self._moving = False
        self._last_move_target = None

    def _send_speed(self, speed_microsteps: float) -> None:
        self._write(SET_TARGET_SPEED, max(1, min(DATA_MAX, round(speed_microsteps / SPEED_UNIT))))

    def _send_move(self, microsteps: int) -> None:
        self._write(MOVE_ABSOLUTE, microsteps)
        self._moving = True
        self._last_move_target = microsteps

    def _send_stop(self) -> None:
        self._write(STOP, 0)

    def _send_home(self) -> None:
        self._write(HOME, 0)
        self._moving = True

    def _poll(self) -> tuple[float, bool]:
        position = self._request(RETURN_CURRENT_POSITION)
        return float(position), self._moving
