"""ATI Net F/T over RDT (UDP), as a ``slave.devices.ForceSensor``.

The driver asks the box for unlimited real-time streaming (request ``>HHI``: header
0x1234, command 2, sample count 0) and a background thread keeps the newest record
(``>IIIiiiiii``: rdt_sequence, ft_sequence, status, Fx..Tz counts). Counts become SI
with the calibration's counts per force (per N) and counts per torque (per N·m), then
turn into the catheter's planar frame through ``rotation`` (sensor axes -> planar axes).

Sequence numbers drop late and duplicated datagrams and count lost ones. A record with a
non-zero status, or no record for ``stale_after`` s, makes ``read()`` raise
:class:`~slave.devices.DeviceError` — after ``read()`` has taken any records already waiting in
the socket (a receive thread the OS did not schedule is not a silent box); while the stream is stale the driver re-sends the
start request every ``restart_interval`` s, so a box that rebooted or a cable that was
replugged resumes by itself. ``bias()`` sends the RDT software-bias command (the box
zeroes itself with the load present at that moment).
"""
from __future__ import annotations

import math
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from slave.devices import DeviceError, Wrench

REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">IIIiiiiii")
HEADER = 0x1234
CMD_STOP, CMD_REALTIME, CMD_BIAS = 0x0000, 0x0002, 0x0042


@dataclass(frozen=True)
class NetFTConfig:
    host: str
    port: int = 49152
    counts_per_force: float = 1_000_000.0
    """Counts per N (the box's calibration page: "Counts per Force")."""
    counts_per_torque: float = 1_000_000.0
    """Counts per N·m."""
    rotation: tuple[tuple[float, float, float], ...] = field(default=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    """3×3 matrix taking sensor-frame vectors to the catheter's planar frame."""
    stale_after: float = 0.05
    """No record for this long (s) is a DeviceError."""
    restart_interval: float = 0.25
    """While stale, re-send the start request this often, s."""
    connect_timeout: float = 1.0
    """The constructor waits this long (s) for the first record."""

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"host must be a non-empty string, got {self.host!r}")
        if not (isinstance(self.port, int) and 0 < self.port < 65536):
            raise ValueError(f"port must be 1..65535, got {self.port!r}")
        for name in ("counts_per_force", "counts_per_torque", "stale_after", "restart_interval", "connect_timeout"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        r = np.asarray(self.rotation, dtype=float)
        if r.shape != (3, 3) or not np.isfinite(r).all() or not np.allclose(r @ r.T, np.eye(3), atol=1e-6):
            raise ValueError(f"rotation must be a 3×3 rotation matrix, got {self.rotation!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "NetFTConfig":
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown Net F/T config key(s): {', '.join(unknown)}")
        values = dict(data)
        if "rotation" in values:
            values["rotation"] = tuple(tuple(float(x) for x in row) for row in values["rotation"])
        return cls(**values)


class NetFTSensor:
    """Streaming Net F/T client; implements ``slave.devices.ForceSensor``."""

    def __init__(self, config: NetFTConfig) -> None:
        self.config = config
        self._rotation = np.asarray(config.rotation, dtype=float)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.settimeout(0.02)
        try:
            self._sock.connect((config.host, config.port))  # only the box's datagrams get through
        except OSError as exc:
            self._sock.close()
            raise DeviceError(f"Net F/T {config.host}:{config.port}: {exc}") from exc
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._latest: Wrench | None = None
        self._latest_t = 0.0
        self._status = 0
        self._last_sequence: int | None = None
        self.records = 0
        self.lost = 0
        self.dropped = 0
        self.restarts = 0
        self._send(CMD_REALTIME)
        self._last_start = time.monotonic()
        self._thread = threading.Thread(target=self._receive, name=f"netft:{config.host}:{config.port}", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + config.connect_timeout
        while self._latest is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if self._latest is None:
            self.close()
            raise DeviceError(f"Net F/T {config.host}:{config.port}: no RDT record within {config.connect_timeout} s")

    # -- ForceSensor ------------------------------------------------------------------
    def read(self) -> Wrench | None:
        with self._lock:
            latest, age, status = self._latest, time.monotonic() - self._latest_t, self._status
        if age > self.config.stale_after and self._drain():
            # records were waiting in the socket: our receive thread was not scheduled, the box
            # did not go silent
            with self._lock:
                latest, age, status = self._latest, time.monotonic() - self._latest_t, self._status
        if status:
            raise DeviceError(f"Net F/T {self.config.host}: status word 0x{status:08X} (sensor error)")
        if latest is None:
            return None
        if age > self.config.stale_after:
            raise DeviceError(f"Net F/T {self.config.host}: no record for {age * 1e3:.0f} ms (stale after "
                              f"{self.config.stale_after * 1e3:.0f} ms)")
        return latest

    def bias(self) -> None:
        self._send(CMD_BIAS)

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        try:
            self._send(CMD_STOP)
        except DeviceError:
            pass
        if hasattr(self, "_thread") and self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self._sock.close()

    def __enter__(self) -> "NetFTSensor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals --------------------------------------------------------------------
    def _send(self, command: int, count: int = 0) -> None:
        try:
            self._sock.send(REQUEST.pack(HEADER, command, count))
        except OSError as exc:  # ICMP unreachable from an earlier send, no route...
            raise DeviceError(f"Net F/T {self.config.host}: {exc}") from exc

    def _to_wrench(self, counts: tuple[int, ...], stamp: float) -> Wrench:
        f = self._rotation @ (np.asarray(counts[:3], dtype=float) / self.config.counts_per_force)
        t = self._rotation @ (np.asarray(counts[3:], dtype=float) / self.config.counts_per_torque)
        return Wrench(fx=float(f[0]), fy=float(f[1]), fz=float(f[2]), stamp=stamp, tz=float(t[2]))

    def _accept(self, sequence: int) -> bool:
        last = self._last_sequence
        if last is not None:
            step = (sequence - last) & 0xFFFF_FFFF
            if step == 0 or step > 0x8000_0000:
                if (last - sequence) & 0xFFFF_FFFF < 1000:
                    self.dropped += 1  # late or duplicated datagram
                    return False
                step = 1  # the box restarted its count (rebooted or restarted streaming)
            self.lost += step - 1
        self._last_sequence = sequence
        return True

    def _drain(self) -> bool:
        """Take the records already waiting in the socket (without blocking); True if any."""
        got = False
        try:
            while select.select([self._sock], [], [], 0.0)[0]:
                got = self._take(self._sock.recv(64), time.monotonic()) or got
        except (OSError, ValueError):  # closed, or ICMP unreachable: nothing waiting
            pass
        return got

    def _take(self, data: bytes, stamp: float) -> bool:
        """One received datagram: True if it was a new record."""
        if len(data) != RECORD.size:
            return False
        sequence, _ft_sequence, status, *counts = RECORD.unpack(data)
        with self._lock:
            if not self._accept(sequence):
                return False
            self.records += 1
            self._status = status
            self._latest, self._latest_t = self._to_wrench(tuple(counts), stamp), stamp
        return True

    def _receive(self) -> None:
        cfg = self.config
        while not self._closed.is_set():
            now = time.monotonic()
            if now - self._latest_t > cfg.stale_after and now - self._last_start > cfg.restart_interval:
                try:
                    self._send(CMD_REALTIME)
                    self.restarts += 1
                except DeviceError:
                    pass
                self._last_start = now
                self._last_sequence = None  # a restarted stream counts from anywhere
            try:
                data = self._sock.recv(64)
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:  # ICMP port unreachable: the box is not listening (yet)
                time.sleep(0.01)
                continue
            self._take(data, time.monotonic())
