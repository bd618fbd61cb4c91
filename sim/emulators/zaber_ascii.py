"""Zaber ASCII protocol (A/X-Series, firmware 6/7) device emulator, single axis.

Command: ``/[device] [axis] [id] command [args][:CC]`` ended by ``\\r``, ``\\n`` or both.
Reply:   ``@dd a [id] OK|RJ IDLE|BUSY WW data[:CC]\\r\\n`` where ``WW`` is the most
important warning flag (``--`` when none) and, on ``RJ``, ``data`` is the reason
(``BADCOMMAND``, ``BADDATA``, ``BADAXIS``). ``CC`` is the LRC checksum: the two's
complement of the byte sum of everything between the start character and the colon,
two upper-case hex digits. A reply carries a checksum when its command did (or when
``comm.checksum`` is 1) and echoes the command's message id.

Moves answer at once (``OK BUSY``); the client polls ``get pos`` / the status field.
Unit conversions (A/X-Series): ``maxspeed`` and ``move vel`` data = microsteps/s × 1.6384,
``accel`` data = microsteps/s² × 1.6384 / 10000.

Robustness rules of this emulator: bytes outside a command (before any ``/``) are
ignored; a new ``/`` abandons a half-received command; backspace erases one byte and
DEL (127) abandons the command; any other control character abandons it too; a command
whose checksum does not match is dropped without reply (its address cannot be trusted);
lines longer than 256 bytes are dropped. Everything that parses but cannot be executed
is answered with ``RJ`` and its reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from sim.emulators.stage import StageModel, StageSpec

VELOCITY_UNIT = 1.6384        # data per microstep/s
ACCEL_UNIT = 1.6384 / 10000   # data per microstep/s²
ACCEL_DATA_MAX = 32767
MAX_LINE = 256

# warning flags, most important first (faults F*, warnings W*, notices N*)
FLAG_PRIORITY = ("FS", "FQ", "WR", "WL", "NI")


def lrc(body: bytes) -> int:
    """Zaber ASCII checksum of ``body`` (the bytes between start character and colon)."""
    return ((sum(body) & 0xFF) ^ 0xFF) + 1 & 0xFF


def frame_command(body: str, checksum: bool = True) -> bytes:
    """``/body[:CC]\\n`` as a client sends it."""
    raw = body.encode("ascii")
    return b"/" + raw + (b":%02X" % lrc(raw) if checksum else b"") + b"\n"


@dataclass(frozen=True)
class Reply:
    device: int
    axis: int
    message_id: int | None
    flag: str
    status: str
    warning: str
    data: str

    def encode(self, checksum: bool) -> bytes:
        fields = [f"{self.device:02d}", str(self.axis)]
        if self.message_id is not None:
            fields.append(f"{self.message_id:02d}")
        fields += [self.flag, self.status, self.warning, self.data]
        body = " ".join(fields).encode("ascii")
        return b"@" + body + (b":%02X" % lrc(body) if checksum else b"") + b"\r\n"


def parse_reply(line: bytes) -> Reply:
    """Parse one ``@...`` reply line (checksum verified when present); ValueError if malformed."""
    text = line.strip()
    if not text.startswith(b"@"):
        raise ValueError(f"not a reply: {line!r}")
    body = text[1:]
    if b":" in body:
        body, cc = body.rsplit(b":", 1)
        if len(cc) != 2 or int(cc, 16) != lrc(body):
            raise ValueError(f"bad checksum in reply {line!r}")
    tokens = body.decode("ascii").split(" ")
    if len(tokens) < 6:
        raise ValueError(f"short reply {line!r}")
    device, axis = int(tokens[0]), int(tokens[1])
    rest = tokens[2:]
    message_id = None
    if rest[0].isdigit():
        message_id, rest = int(rest[0]), rest[1:]
    if len(rest) < 4 or rest[0] not in ("OK", "RJ"):
        raise ValueError(f"malformed reply {line!r}")
    return Reply(device, axis, message_id, rest[0], rest[1], rest[2], " ".join(rest[3:]))


@dataclass
class AsciiStats:
    commands: int = 0
    rejected: int = 0
    dropped: int = 0
    by_command: dict[str, int] = field(default_factory=dict)


class _Reject(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class ZaberAsciiDevice:
    """Protocol handler for one single-axis A/X-Series device (see :class:`SerialEmulator`)."""

    def __init__(self, stage: StageModel | None = None, number: int = 1,
                 device_id: int = 50081, firmware: str = "7.38", homed: bool = True) -> None:
        if not 1 <= number <= 99:
            raise ValueError(f"device number must be 1..99, got {number!r}")
        self.stage = stage if stage is not None else StageModel(StageSpec())
        self.number = number
        self.device_id = device_id
        self.firmware = firmware
        self.stats = AsciiStats()
        self._line: bytearray | None = None
        self._warnings: set[str] = set()
        if not homed:
            self.stage.lose_reference()
            self._warnings.add("WR")
        self._comm_checksum = 0
        self._limit_min = 0
        self._limit_max = self.stage.spec.max_position

    # -- framing --------------------------------------------------------------------
    def feed(self, data: bytes, now: float) -> list[bytes]:
        replies: list[bytes] = []
        for byte in data:
            if byte == ord("/"):
                if self._line:
                    self.stats.dropped += 1
                self._line = bytearray()
            elif self._line is None:
                continue  # outside a command
            elif byte in (0x0D, 0x0A):
                line, self._line = bytes(self._line), None
                reply = self._handle_line(line, now)
                if reply is not None:
                    replies.append(reply)
            elif byte == 0x08:
                if self._line:
                    self._line.pop()
            elif byte == 0x7F or not 0x20 <= byte <= 0x7E or len(self._line) >= MAX_LINE:
                self.stats.dropped += 1
                self._line = None
            else:
                self._line.append(byte)
        return replies

    def poll(self, now: float) -> list[bytes]:
        self.stage.update(now)
        if self.stage.take_limit_event():
            self._warnings.add("WL")
        if self.stage.homed:
            self._warnings.discard("WR")
        return []

    # -- parsing --------------------------------------------------------------------
    def _handle_line(self, line: bytes, now: float) -> bytes | None:
        checksum = False
        if b":" in line:
            line, cc = line.rsplit(b":", 1)
            try:
                ok = len(cc) == 2 and int(cc, 16) == lrc(line)
            except ValueError:
                ok = False
            if not ok:
                self.stats.dropped += 1
                return None
            checksum = True
        tokens = line.decode("ascii").split()
        numbers: list[int] = []
        while tokens and tokens[0].isdigit() and len(numbers) < 3:
            numbers.append(int(tokens.pop(0)))
        device = numbers[0] if numbers else 0
        axis = numbers[1] if len(numbers) > 1 else 0
        message_id = numbers[2] if len(numbers) > 2 else None
        if device not in (0, self.number):
            return None  # for another device on the chain
        if message_id is not None and message_id > 99:
            message_id = None
        self.stats.commands += 1
        self.stats.by_command[" ".join(tokens[:2])] = self.stats.by_command.get(" ".join(tokens[:2]), 0) + 1
        self.stage.update(now)
        try:
            if axis not in (0, 1):
                raise _Reject("BADAXIS")
            flag, data = "OK", self._execute(tokens, now)
        except _Reject as rej:
            self.stats.rejected += 1
            flag, data = "RJ", rej.reason
        self.stage.update(now)
        reply = Reply(self.number, axis, message_id, flag, "BUSY" if self.stage.busy else "IDLE",
                      self._warning_flag(), data)
        return reply.encode(checksum or self._comm_checksum == 1)

    def _warning_flag(self) -> str:
        for flag in FLAG_PRIORITY:
            if flag in self._warnings:
                return flag
        return "--"

    @staticmethod
    def _number(tokens: list[str], index: int) -> float:
        try:
            value = float(tokens[index])
        except (IndexError, ValueError):
            raise _Reject("BADDATA") from None
        if not math.isfinite(value):
            raise _Reject("BADDATA")
        return value

    # -- commands -------------------------------------------------------------------
    def _execute(self, tokens: list[str], now: float) -> str:
        stage = self.stage
        if not tokens:
            return "0"  # an empty command is a status query
        command, args = tokens[0], tokens[1:]
        if command == "move":
            if not args:
                raise _Reject("BADCOMMAND")
            kind = args[0]
            if kind in ("abs", "rel"):
                value = self._number(args, 1)
                target = value if kind == "abs" else round(stage.position) + value
                if target != int(target) or not self._limit_min <= target <= self._limit_max:
                    raise _Reject("BADDATA")
                self._note_interrupt()
                stage.move_absolute(target, now)
            elif kind in ("min", "max"):
                self._note_interrupt()
                stage.move_absolute(self._limit_min if kind == "min" else self._limit_max, now)
            elif kind == "vel":
                value = self._number(args, 1) / VELOCITY_UNIT
                if abs(value) > stage.spec.max_speed:
                    raise _Reject("BADDATA")
                self._note_interrupt()
                stage.move_velocity(value, now)
            else:
                raise _Reject("BADCOMMAND")
            return "0"
        if command == "stop":
            if stage.busy:
                self._warnings.add("NI")
            stage.stop(now)
            return "0"
        if command == "home":
            self._note_interrupt()
            stage.home(now)
            return "0"
        if command == "get":
            if not args:
                raise _Reject("BADCOMMAND")
            return self._get(args[0])
        if command == "set":
            if len(args) < 2:
                raise _Reject("BADDATA" if args else "BADCOMMAND")
            self._set(args[0], self._number(args, 1), now)
            return "0"
        if command == "warnings":
            if args[:1] == ["clear"]:
                reported = sorted(self._warnings)
                self._warnings = {w for w in self._warnings if w in ("WR",)}  # conditions that persist
                return " ".join([f"{len(reported):02d}", *reported])
            if args:
                raise _Reject("BADCOMMAND")
            return " ".join([f"{len(self._warnings):02d}", *sorted(self._warnings)])
        raise _Reject("BADCOMMAND")

    def _note_interrupt(self) -> None:
        if self.stage.busy:
            self._warnings.add("NI")

    def _get(self, name: str) -> str:
        stage = self.stage
        values = {
            "pos": lambda: str(round(stage.position)),
            "maxspeed": lambda: str(round(stage.speed * VELOCITY_UNIT)),
            "accel": lambda: str(max(1, round(stage.accel * ACCEL_UNIT))),
            "limit.min": lambda: str(self._limit_min),
            "limit.max": lambda: str(self._limit_max),
            "resolution": lambda: "64",
            "comm.checksum": lambda: str(self._comm_checksum),
            "device.id": lambda: str(self.device_id),
            "version": lambda: self.firmware,
        }
        if name not in values:
            raise _Reject("BADCOMMAND")
        return values[name]()

    def _set(self, name: str, value: float, now: float) -> None:
        stage = self.stage
        if name == "maxspeed":
            speed = value / VELOCITY_UNIT
            if not 0 < speed <= stage.spec.max_speed:
                raise _Reject("BADDATA")
            stage.set_speed(speed)
        elif name == "accel":
            if not 0 < value <= ACCEL_DATA_MAX:
                raise _Reject("BADDATA")
            stage.set_accel(value / ACCEL_UNIT)
        elif name == "pos":
            if value != int(value) or not stage.in_range(value):
                raise _Reject("BADDATA")
            stage.set_position(value, now)
        elif name in ("limit.min", "limit.max"):
            if value != int(value) or not stage.in_range(value):
                raise _Reject("BADDATA")
            if name == "limit.min":
                self._limit_min = int(value)
            else:
                self._limit_max = int(value)
        elif name == "comm.checksum":
            if value not in (0, 1):
                raise _Reject("BADDATA")
            self._comm_checksum = int(value)
        else:
            raise _Reject("BADCOMMAND")
