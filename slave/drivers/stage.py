"""What the Zaber stage drivers share: configuration, unit conversion, the streaming I/O loop.

The slave calls :meth:`StreamingStage.command` every loop tick (500 Hz). A serial stage
cannot take that — a 6-byte binary message at 9600 baud occupies the line for 6.25 ms —
so the driver keeps only the *latest* target and a background thread sends it at most
``command_hz`` times a second, and only when it moved by more than ``deadband`` since the
last one sent; the stage's own trapezoidal profile (speed and acceleration limits) does
the interpolation in between. The same thread polls the position ``poll_hz`` times a
second; :meth:`read` returns the newest poll and never touches the wire.

Failures: a reply timeout, a rejected command or a lost port are raised by the next
:meth:`read` as :class:`~slave.devices.DeviceError` with a message saying which. A lost
port is reopened every ``reconnect_interval`` s; after a reconnection the device is
re-initialised and the old target is dropped (the stage holds still until the next
:meth:`command`).
"""
from __future__ import annotations

import math
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields, replace
from typing import Any, Mapping

import serial

from slave.devices import DeviceError, StageState


@dataclass(frozen=True)
class StageConfig:
    """One Zaber stage on the handle knob. Lengths in m, times in s."""

    port: str
    """Serial device path (``/dev/ttyUSB0``, ``/dev/serial/by-id/...``)."""
    microstep_m: float
    """Carriage travel per microstep, m (product data sheet, at the configured resolution)."""
    device: int = 1
    """Device number on the daisy chain."""
    axis: int = 1
    """Axis number (ASCII protocol only)."""
    baud: int | None = None
    """Line rate; None = the protocol's factory default (binary 9600, ASCII 115200)."""
    zero_microsteps: int = 0
    """Stage position (microsteps) where the handle displacement is 0."""
    direction: int = 1
    """+1 if stage microsteps grow with handle displacement, -1 if the stage is mounted reversed."""
    handle_min: float = 0.0
    handle_max: float = 0.021
    """Commands are clamped to [handle_min, handle_max] handle displacement, m."""
    max_speed: float = 0.02
    """Handle speed ceiling, m/s."""
    accel: float = 0.2
    """Stage acceleration set at connection, m/s²."""
    timeout: float = 0.5
    """A reply slower than this, or no position for this long, is a DeviceError, s."""
    command_hz: float | None = None
    """Most move commands sent per second; None = the protocol's default (binary 25, ASCII 50)."""
    poll_hz: float = 20.0
    """Position polls per second."""
    deadband: float = 2e-6
    """A new target closer than this to the last one sent is not sent, m."""
    reconnect_interval: float = 0.5
    """Wait between attempts to reopen a lost port, s."""

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port:
            raise ValueError(f"port must be a non-empty path, got {self.port!r}")
        for name in ("microstep_m", "max_speed", "accel", "timeout", "command_hz", "poll_hz", "reconnect_interval"):
            value = getattr(self, name)
            if value is None and name == "command_hz":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.deadband) and self.deadband >= 0):
            raise ValueError(f"deadband must be finite and >= 0, got {self.deadband!r}")
        if not (math.isfinite(self.handle_min) and math.isfinite(self.handle_max) and self.handle_min < self.handle_max):
            raise ValueError(f"need finite handle_min < handle_max, got {self.handle_min!r}, {self.handle_max!r}")
        if self.direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {self.direction!r}")
        if self.baud is not None and not (isinstance(self.baud, int) and self.baud > 0):
            raise ValueError(f"baud must be a positive integer, got {self.baud!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "StageConfig":
        """Build from a JSON mapping; unknown keys are a ValueError naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown stage config key(s): {', '.join(unknown)}")
        return cls(**dict(data))

    # -- unit conversion ------------------------------------------------------------
    def to_microsteps(self, handle: float) -> int:
        """Handle displacement (m) -> stage position (microsteps)."""
        return self.zero_microsteps + self.direction * round(handle / self.microstep_m)

    def to_handle(self, microsteps: float) -> float:
        """Stage position (microsteps) -> handle displacement (m)."""
        return self.direction * (microsteps - self.zero_microsteps) * self.microstep_m

    def speed_microsteps(self, speed: float) -> float:
        """Handle speed (m/s) -> microsteps/s."""
        return speed / self.microstep_m


class DeviceTimeout(DeviceError):
    """The device did not answer in time (the port itself is still there)."""


class StreamingStage(ABC):
    """Actuator over a serial Zaber stage; protocol specifics live in the subclasses.

    Subclass hooks run on the I/O thread only: :meth:`_connect` (open the port with
    :meth:`_open_port` and initialise the device; raise on failure), :meth:`_send_speed`,
    :meth:`_send_move`, :meth:`_send_stop`, :meth:`_send_home` and :meth:`_poll` (returns position in
    microsteps and whether the stage is moving; raises :class:`DeviceTimeout`).
    """

    DEFAULT_BAUD = 9600
    DEFAULT_COMMAND_HZ = 25.0
    _serial: "serial.Serial | None" = None

    def __init__(self, config: StageConfig, connect_timeout: float | None = None) -> None:
        config = replace(config, baud=config.baud or self.DEFAULT_BAUD,
                         command_hz=config.command_hz or self.DEFAULT_COMMAND_HZ)
        self.config = config
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._connected = threading.Event()
        self._target: int | None = None
        self._speed: float = config.speed_microsteps(config.max_speed)
        self._sent_target: int | None = None
        self._sent_speed: float | None = None
        self._stop_requested = False
        self._home_requested = False
        self._state: StageState | None = None
        self._last_reply = 0.0
        self._error: str | None = None
        self._comm_error: str | None = None
        self._fault: str | None = None
        self.moves_sent = 0
        self.polls_sent = 0
        self.reconnects = 0
        self._thread = threading.Thread(target=self._run, name=f"{type(self).__name__}:{config.port}", daemon=True)
        self._thread.start()
        wait = config.timeout * 4 if connect_timeout is None else connect_timeout
        if not self._connected.wait(wait):
            message = self._comm_error or "no answer"
            self.close()
            raise DeviceError(f"stage on {config.port}: could not connect within {wait:.2f} s: {message}")

    # -- Actuator -------------------------------------------------------------------
    def read(self) -> StageState:
        with self._lock:
            if self._error is not None:
                error, self._error = self._error, None
                raise DeviceError(error)
            if self._comm_error is not None:
                raise DeviceError(self._comm_error)
            state = self._state
            age = time.monotonic() - self._last_reply
        if state is None or age > self.config.timeout:
            raise DeviceError(f"stage on {self.config.port}: no position reply for {age:.2f} s (timeout {self.config.timeout} s)")
        return state

    def command(self, position: float, speed: float) -> None:
        if not (math.isfinite(position) and math.isfinite(speed)):
            raise ValueError(f"position and speed must be finite, got {position!r}, {speed!r}")
        cfg = self.config
        position = min(max(position, cfg.handle_min), cfg.handle_max)
        speed = min(max(speed, 0.0), cfg.max_speed)
        with self._lock:
            if speed <= 0.0:
                self._stop_requested, self._target = True, None
            else:
                self._target = cfg.to_microsteps(position)
                self._speed = cfg.speed_microsteps(speed)
        # no wake-up: the I/O thread picks the newest target on its own schedule

    def stop(self) -> None:
        with self._lock:
            self._stop_requested, self._target = True, None
        self._wake.set()

    def home(self) -> None:
        """Start the stage's homing run (toward its home sensor, position 0 afterwards).
        Returns at once; ``read().moving`` says when it is done. Drops the current target."""
        with self._lock:
            self._home_requested, self._target = True, None
        self._wake.set()

    def close(self) -> None:
        if self._closed.is_set():
            return
        self.stop()
        self._closed.set()
        self._wake.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0 + self.config.timeout)

    def __enter__(self) -> "StreamingStage":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- for subclasses ---------------------------------------------------------------
    def _report_error(self, message: str) -> None:
        """A rejected command: raised once by the next read()."""
        with self._lock:
            self._error = f"stage on {self.config.port}: {message}"

    def _set_fault(self, fault: str | None) -> None:
        with self._lock:
            self._fault = fault

    @abstractmethod
    def _connect(self) -> None: ...

    def _open_port(self, read_timeout: float) -> "serial.Serial":
        """Open the configured port (8N1) and drop whatever was already buffered."""
        cfg = self.config
        self._serial = serial.Serial(cfg.port, cfg.baud, bytesize=8, parity="N", stopbits=1,
                                     timeout=read_timeout, write_timeout=cfg.timeout)
        self._serial.reset_input_buffer()
        return self._serial

    def _disconnect(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            finally:
                self._serial = None

    @abstractmethod
    def _send_speed(self, speed_microsteps: float) -> None: ...

    @abstractmethod
    def _send_move(self, microsteps: int) -> None: ...

    @abstractmethod
    def _send_stop(self) -> None: ...

    @abstractmethod
    def _send_home(self) -> None: ...

    @abstractmethod
    def _poll(self) -> tuple[float, bool]: ...

    # -- I/O thread ---------------------------------------------------------------------
    def _run(self) -> None:
        cfg = self.config
        period = 1.0 / max(cfg.command_hz, cfg.poll_hz)
        next_poll = next_move = 0.0
        ever_connected = False
        while not self._closed.is_set():
            if not self._connected.is_set():
                try:
                    self._connect()
                    with self._lock:
                        self._target, self._sent_target, self._sent_speed = None, None, None
                        self._stop_requested = self._home_requested = False
                    self._service(poll_due=True, move_due=False)  # a first position before anyone reads
                except Exception as exc:  # port missing, device silent, bad reply
                    with self._lock:
                        self._comm_error = f"stage on {cfg.port}: not connected: {exc}"
                    self._safe_disconnect()
                    self._closed.wait(cfg.reconnect_interval)
                    continue
                with self._lock:
                    self._comm_error = None
                if ever_connected:
                    self.reconnects += 1
                ever_connected = True
                self._connected.set()
            try:
                now = time.monotonic()
                poll_due, move_due = now >= next_poll, now >= next_move
                if self._service(poll_due, move_due):
                    next_move = now + 1.0 / cfg.command_hz
                if poll_due:
                    next_poll = now + 1.0 / cfg.poll_hz
            except DeviceTimeout as exc:
                with self._lock:
                    self._error = f"stage on {cfg.port}: {exc}"
            except Exception as exc:  # the port went away (SerialException, OSError)
                with self._lock:
                    self._comm_error = f"stage on {cfg.port}: connection lost: {exc}"
                self._connected.clear()
                self._safe_disconnect()
                continue
            self._wake.wait(min(max(min(next_poll, next_move) - time.monotonic(), 0.001), period))
            self._wake.clear()
        if self._connected.is_set():
            try:
                self._send_stop()
            except Exception:
                pass
        self._safe_disconnect()

    def _safe_disconnect(self) -> None:
        try:
            self._disconnect()
        except Exception:
            pass

    def _service(self, poll_due: bool, move_due: bool) -> bool:
        """One I/O cycle: a pending stop, else the newest target if a move is due, then a
        poll if due. Returns whether a move was sent."""
        cfg = self.config
        moved = False
        with self._lock:
            stop, self._stop_requested = self._stop_requested, False
            home, self._home_requested = self._home_requested, False
            target, speed = self._target, self._speed
        if stop:
            self._send_stop()
            self._sent_target = None
        elif home:
            self._send_home()
            self._sent_target = None
        elif target is not None and move_due:
            speed_changed = self._sent_speed is None or abs(speed - self._sent_speed) > 0.02 * self._sent_speed
            if speed_changed:
                self._send_speed(speed)
                self._sent_speed = speed
            deadband_steps = cfg.deadband / cfg.microstep_m
            if self._sent_target is None or abs(target - self._sent_target) > deadband_steps or speed_changed:
                self._send_move(target)
                self._sent_target = target
                self.moves_sent += 1
                moved = True
        if poll_due or stop or home:
            position, moving = self._poll()
            self.polls_sent += 1
            now = time.monotonic()
            with self._lock:
                self._state = StageState(position=cfg.to_handle(position), moving=moving, stamp=now, fault=self._fault)
                self._last_reply = now
        return moved
