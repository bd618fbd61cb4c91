"""Zaber A/X-Series stage over the ASCII protocol (pyserial), as a ``slave.devices.Actuator``.

Every command goes out as ``/device axis id command:CC`` with a message id (00-99) and an
LRC checksum; a reply counts only if its checksum holds and it echoes the id, so a stale
or corrupted line can never be taken for the answer to another command. Moves are
acknowledged at once (``OK BUSY``); the position poll's status field says whether the
stage is still moving. ``RJ`` replies become a :class:`~slave.devices.DeviceError` on the
next ``read()`` naming the command and the reason; fault flags (``F*``) and a missing
home reference (``WR``) show up in ``StageState.fault``.

Units (A/X-Series): ``maxspeed`` data = microsteps/s × 1.6384, ``accel`` data =
microsteps/s² × 1.6384 / 10000. Streaming, timeouts and reconnection: see
:mod:`slave.drivers.stage`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import serial

from slave.devices import DeviceError
from slave.drivers.stage import DeviceTimeout, StageConfig, StreamingStage

VELOCITY_UNIT = 1.6384
ACCEL_UNIT = 1.6384 / 10000

FLAG_MEANINGS = {
    "FF": "critical system error", "FS": "stalled and stopped", "FT": "excessive twist",
    "FE": "limit error", "FQ": "encoder error", "FD": "driver disabled", "FO": "driver temperature high",
    "FB": "stream bounds error", "FP": "interpolated path deviation", "FM": "peripheral not supported",
    "WR": "no reference position (home the stage)",
}


def lrc(body: bytes) -> int:
    """Zaber ASCII checksum: two's complement of the byte sum, modulo 256."""
    return (-sum(body)) & 0xFF


@dataclass(frozen=True)
class AsciiReply:
    device: int
    axis: int
    message_id: int | None
    flag: str
    status: str
    warning: str
    data: str


def parse_reply(line: bytes) -> AsciiReply | None:
    """A reply line (``@...``) with a valid checksum, or None for anything else (alerts,
    info lines, noise, a checksum that does not match)."""
    text = line.strip()
    if not text.startswith(b"@"):
        return None
    body = text[1:]
    if b":" in body:
        body, cc = body.rsplit(b":", 1)
        try:
            if len(cc) != 2 or int(cc, 16) != lrc(body):
                return None
        except ValueError:
            return None
    try:
        tokens = body.decode("ascii").split(" ")
        device, axis, rest = int(tokens[0]), int(tokens[1]), tokens[2:]
        message_id = None
        if rest and rest[0].isdigit():
            message_id, rest = int(rest[0]), rest[1:]
        if len(rest) < 4 or rest[0] not in ("OK", "RJ"):
            return None
        return AsciiReply(device, axis, message_id, rest[0], rest[1], rest[2], " ".join(rest[3:]))
    except (ValueError, IndexError, UnicodeDecodeError):
        return None


class ZaberAsciiStage(StreamingStage):
    """A/X-Series stage; ``config.baud`` defaults to the factory 115200."""

    DEFAULT_BAUD = 115200
    DEFAULT_COMMAND_HZ = 50.0

    def __init__(self, config: StageConfig, connect_timeout: float | None = None) -> None:
        self._serial: serial.Serial | None = None
        self._buf = b""
        self._next_id = 0
        self.bytes_sent = 0
        super().__init__(config, connect_timeout)

    # -- wire -------------------------------------------------------------------------
    def _transact(self, text: str) -> AsciiReply:
        """Send one command and wait for its reply (matched by message id)."""
        assert self._serial is not None
        cfg = self.config
        message_id = self._next_id
        self._next_id = (self._next_id + 1) % 100
        body = f"{cfg.device} {cfg.axis} {message_id:02d} {text}".encode("ascii")
        line = b"/" + body + b":%02X" % lrc(body) + b"\n"
        self._serial.write(line)
        self.bytes_sent += len(line)
        deadline = time.monotonic() + cfg.timeout
        while time.monotonic() < deadline:
            while b"\n" in self._buf:
                raw, self._buf = self._buf.split(b"\n", 1)
                reply = parse_reply(raw)
                if reply is None or reply.message_id != message_id or reply.device != cfg.device:
                    continue  # alert, info, noise or a late reply to an earlier command
                self._note_flags(reply)
                if reply.flag == "RJ":
                    self._report_error(f"device {cfg.device} rejected {text!r}: {reply.data}")
                return reply
            self._buf += self._serial.read(max(1, self._serial.in_waiting))
            if len(self._buf) > 4096:
                self._buf = self._buf[-512:]  # a line that never ends is noise
        raise DeviceTimeout(f"no reply to {text!r} within {cfg.timeout} s")

    def _note_flags(self, reply: AsciiReply) -> None:
        flag = reply.warning
        if flag.startswith("F") or flag == "WR":
            self._set_fault(f"{flag}: {FLAG_MEANINGS.get(flag, 'device fault')}")
        else:
            self._set_fault(None)

    # -- StreamingStage hooks -----------------------------------------------------------
    def _connect(self) -> None:
        cfg = self.config
        self._open_port(read_timeout=0.002)
        self._buf = b""
        reply = self._transact("get pos")
        if reply.flag != "OK":
            raise DeviceError(f"device {cfg.device} axis {cfg.axis} refused 'get pos': {reply.data}")
        accel = max(1, round(cfg.accel / cfg.microstep_m * ACCEL_UNIT))
        reply = self._transact(f"set accel {accel}")
        if reply.flag != "OK":
            raise DeviceError(f"device refused 'set accel {accel}': {reply.data}")

    def _send_speed(self, speed_microsteps: float) -> None:
        self._transact(f"set maxspeed {max(1, round(speed_microsteps * VELOCITY_UNIT))}")

    def _send_move(self, microsteps: int) -> None:
        self._transact(f"move abs {microsteps}")

    def _send_stop(self) -> None:
        self._transact("stop")

    def _send_home(self) -> None:
        self._transact("home")

    def _poll(self) -> tuple[float, bool]:
        reply = self._transact("get pos")
        if reply.flag != "OK":
            raise DeviceTimeout(f"position poll refused: {reply.data}")
        try:
            position = float(reply.data.split()[0])
        except (ValueError, IndexError):
            raise DeviceTimeout(f"position poll returned {reply.data!r}") from None
        return position, reply.status == "BUSY"
