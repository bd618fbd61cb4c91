"""ATI Net F/T RDT-over-UDP emulator.

Request (8 bytes, big-endian ``>HHI``): header 0x1234, command, sample count (0 = stream
until told to stop). Commands: 0x0000 stop streaming, 0x0002 start real-time streaming,
0x0003 start buffered streaming (served like real-time here), 0x0041 reset threshold
latch, 0x0042 set software bias. Each record (36 bytes, ``>IIIiiiiii``): rdt_sequence
(counts records sent), ft_sequence (counts internal samples), status (0 = healthy, bit 31
set on an error), then Fx, Fy, Fz, Tx, Ty, Tz in counts; counts = value ×
``counts_per_force`` (per N) or ``counts_per_torque`` (per N·m), as the device's
calibration reports. Records go to the address that sent the last start request.
Datagrams of the wrong size or header are ignored, as the device does.

The wrench comes from a :class:`~sim.emulators.force_source.ForceSource` sampled at the
record rate, in the sensor's frame.
"""
from __future__ import annotations

import math
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from sim.emulators.force_source import ForceSource

REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">IIIiiiiii")
HEADER = 0x1234
CMD_STOP, CMD_REALTIME, CMD_BUFFERED, CMD_RESET_LATCH, CMD_BIAS = 0x0000, 0x0002, 0x0003, 0x0041, 0x0042
STATUS_ERROR = 0x8000_0000
INT32 = 2**31 - 1


def request(command: int, sample_count: int = 0) -> bytes:
    """One RDT request datagram."""
    return REQUEST.pack(HEADER, command, sample_count)


@dataclass(frozen=True)
class NetFTConfig:
    counts_per_force: float = 1_000_000.0
    """Counts per N."""
    counts_per_torque: float = 1_000_000.0
    """Counts per N·m."""
    rate_hz: float = 1000.0
    """RDT output rate, records/s."""
    internal_rate_hz: float = 7000.0
    """Rate of the internal ft_sequence counter, samples/s."""

    def __post_init__(self) -> None:
        for name in ("counts_per_force", "counts_per_torque", "rate_hz", "internal_rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"NetFTConfig.{name} must be finite and > 0, got {value!r}")


class NetFTEmulator:
    """Serves RDT on a UDP socket from two daemon threads (requests and streaming)."""

    def __init__(self, source: ForceSource, host: str = "127.0.0.1", port: int = 0,
                 config: NetFTConfig = NetFTConfig(), clock: Callable[[], float] = time.monotonic) -> None:
        self.source = source
        self.config = config
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, port))
        self._sock.settimeout(0.05)
        self.address: tuple[str, int] = self._sock.getsockname()
        self._lock = threading.Lock()
        self._target: tuple[str, int] | None = None
        self._remaining = 0          # records left; -1 = unlimited
        self._bias = (0,) * 6
        self._rdt_sequence = 0
        self._t0 = clock()
        self._muted = threading.Event()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self.requests_ignored = 0
        self.records_sent = 0
        self._rx = threading.Thread(target=self._serve_requests, name="netft-rx", daemon=True)
        self._tx = threading.Thread(target=self._stream, name="netft-tx", daemon=True)
        self._rx.start()
        self._tx.start()

    @property
    def endpoint(self) -> str:
        return f"{self.address[0]}:{self.address[1]}"

    def mute(self, muted: bool = True) -> None:
        """Stop (or resume) both answering and streaming: the sensor box loses power.
        Unmuting does not resume streaming; the client has to ask again, as after a reboot."""
        if muted:
            self._muted.set()
            with self._lock:
                self._target, self._remaining = None, 0
        else:
            self._muted.clear()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._rx.join(timeout=2.0)
        self._tx.join(timeout=2.0)
        self._sock.close()

    def __enter__(self) -> "NetFTEmulator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- requests -------------------------------------------------------------------
    def _serve_requests(self) -> None:
        while not self._stop.is_set():
            try:
                data, sender = self._sock.recvfrom(2048)
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            if self._muted.is_set():
                continue
            if len(data) != REQUEST.size:
                self.requests_ignored += 1
                continue
            header, command, count = REQUEST.unpack(data)
            if header != HEADER:
                self.requests_ignored += 1
                continue
            with self._lock:
                if command in (CMD_REALTIME, CMD_BUFFERED):
                    self._target, self._remaining = sender, (count if count > 0 else -1)
                    self._wake.set()
                elif command == CMD_STOP:
                    self._target, self._remaining = None, 0
                elif command == CMD_BIAS:
                    counts, _ = self._sample(self._clock(), biased=False)
                    self._bias = counts
                elif command == CMD_RESET_LATCH:
                    pass  # no threshold monitoring emulated; nothing is ever latched
                else:
                    self.requests_ignored += 1

    # -- streaming ------------------------------------------------------------------
    def _sample(self, now: float, biased: bool = True) -> tuple[tuple[int, ...], int]:
        """(counts Fx..Tz, status) at time ``now``."""
        status = 0
        try:
            values = [float(v) for v in self.source.wrench(now)]
            if len(values) != 6 or not all(math.isfinite(v) for v in values):
                raise ValueError(f"force source returned {values!r}")
        except Exception:
            return (0,) * 6, STATUS_ERROR
        scale = (self.config.counts_per_force,) * 3 + (self.config.counts_per_torque,) * 3
        counts = []
        for i, (v, k) in enumerate(zip(values, scale)):
            c = round(v * k) - (self._bias[i] if biased else 0)
            if abs(c) > INT32:
                c, status = max(-INT32, min(INT32, c)), STATUS_ERROR  # saturated
            counts.append(c)
        return tuple(counts), status

    def _stream(self) -> None:
        period = 1.0 / self.config.rate_hz
        next_t = self._clock()
        while not self._stop.is_set():
            with self._lock:
                target = self._target
            if target is None:
                self._wake.wait(0.1)
                self._wake.clear()
                next_t = self._clock()
                continue
            now = self._clock()
            if now < next_t:
                time.sleep(next_t - now)
                continue
            next_t = max(next_t + period, now - period)  # no catch-up burst after a stall
            with self._lock:
                if self._target is None:
                    continue
                counts, status = self._sample(now)
                ft_sequence = int((now - self._t0) * self.config.internal_rate_hz) & 0xFFFF_FFFF
                packet = RECORD.pack(self._rdt_sequence & 0xFFFF_FFFF, ft_sequence, status, *counts)
                self._rdt_sequence += 1
                if self._remaining > 0:
                    self._remaining -= 1
                    if self._remaining == 0:
                        self._target = None
            try:
                self._sock.sendto(packet, target)
                self.records_sent += 1
            except OSError:
                pass
