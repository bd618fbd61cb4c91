"""Serial ADC emulator: the strain sensor's photodiode voltages on a simple line protocol.

A small USB microcontroller ADC (CDC serial, no baud pacing) samples named channels at a set
rate and streams them as text lines. Every line the device sends ends in ``*HH\\r\\n``,
where ``HH`` is the XOR of all bytes before the ``*``, two upper-case hex digits.

Host → device (one command per line, ``\\n`` or ``\\r\\n``; case-sensitive):

``ID?``          → ``ID,strain-adc,<n>,<name1>;<name2>...,<rate>*HH``
``RATE,<hz>``    → ``OK,RATE,<hz>*HH`` (integer 1-2000), else ``ERR,bad rate*HH``
``START``        → ``OK,START*HH``, then one data line per sample period
``STOP``         → ``OK,STOP*HH``; streaming stops
anything else    → ``ERR,unknown command*HH``; a line over 64 bytes → ``ERR,line too long*HH``

Data: ``D,<seq>,<uV1>,<uV2>...*HH`` with ``seq`` counting samples modulo 65536 (a gap tells
the host that lines were lost) and each channel in integer microvolts, clipped to ±10 V.
Samples are due on the rate's grid from ``START``; a host that stalls gets at most
``MAX_BACKLOG`` lines at once (older ones are dropped, and ``seq`` shows the gap).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

MAX_LINE = 64
MAX_BACKLOG = 50
RATE_MIN, RATE_MAX = 1, 2000
FULL_SCALE_UV = 10_000_000


def checksum(body: bytes) -> int:
    """XOR of the bytes of ``body``."""
    x = 0
    for b in body:
        x ^= b
    return x


def frame(body: str) -> bytes:
    """``body*HH\\r\\n``."""
    raw = body.encode("ascii")
    return raw + b"*%02X\r\n" % checksum(raw)


VoltageFn = Callable[[float], Sequence[float]]
"""Time (s, the emulator's clock) → one voltage per channel, V."""


class StrainAdcDevice:
    """Protocol handler (for :class:`sim.emulators.pty_port.SerialEmulator`) of the ADC
    sampling ``volts(t)`` on ``channels``."""

    def __init__(self, volts: VoltageFn, channels: Sequence[str] = ("top", "bottom"), rate_hz: int = 500) -> None:
        if not channels or not all(isinstance(c, str) and c and c.isalnum() for c in channels):
            raise ValueError(f"channels must be non-empty alphanumeric names, got {channels!r}")
        if not (isinstance(rate_hz, int) and RATE_MIN <= rate_hz <= RATE_MAX):
            raise ValueError(f"rate_hz must be an integer {RATE_MIN}-{RATE_MAX}, got {rate_hz!r}")
        self.volts = volts
        self.channels = tuple(channels)
        self.rate_hz = rate_hz
        self.streaming = False
        self.seq = 0
        self._next_t: float | None = None
        self._buf = b""
        self.dropped = 0
        """Samples not sent because the backlog exceeded ``MAX_BACKLOG``."""

    # -- ProtocolHandler ------------------------------------------------------------------
    def feed(self, data: bytes, now: float) -> list[bytes]:
        self._buf += data
        out: list[bytes] = []
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            out += self.command(line.rstrip(b"\r"), now)
        if len(self._buf) > MAX_LINE:
            self._buf = b""
            out.append(frame("ERR,line too long"))
        return out

    def poll(self, now: float) -> list[bytes]:
        if not self.streaming or self._next_t is None:
            return []
        period = 1.0 / self.rate_hz
        due = int(math.floor((now - self._next_t) / period + 1e-9)) + 1
        if due <= 0:
            return []
        if due > MAX_BACKLOG:
            skip = due - MAX_BACKLOG
            self.dropped += skip
            self.seq = (self.seq + skip) % 65536
            self._next_t += skip * period
            due = MAX_BACKLOG
        out = []
        for _ in range(due):
            out.append(self.data_line(self.volts(self._next_t)))
            self._next_t += period
        return out

    # -- protocol -------------------------------------------------------------------------
    def command(self, line: bytes, now: float) -> list[bytes]:
        """Reply to one command line (without its terminator)."""
        if len(line) > MAX_LINE:
            return [frame("ERR,line too long")]
        try:
            text = line.decode("ascii").strip()
        except UnicodeDecodeError:
            return [frame("ERR,unknown command")]
        if text == "ID?":
            return [frame(f"ID,strain-adc,{len(self.channels)},{';'.join(self.channels)},{self.rate_hz}")]
        if text.startswith("RATE,"):
            arg = text[5:]
            if not arg.isdigit() or not RATE_MIN <= int(arg) <= RATE_MAX:
                return [frame("ERR,bad rate")]
            self.rate_hz = int(arg)
            if self.streaming:
                self._next_t = now
            return [frame(f"OK,RATE,{self.rate_hz}")]
        if text == "START":
            self.streaming = True
            self._next_t = now
            return [frame("OK,START")]
        if text == "STOP":
            self.streaming = False
            self._next_t = None
            return [frame("OK,STOP")]
        return [frame("ERR,unknown command")]

    def data_line(self, volts: Sequence[float]) -> bytes:
        """One data line for the voltages ``volts`` (V); advances ``seq``."""
        if len(volts) != len(self.channels):
            raise ValueError(f"expected {len(self.channels)} voltages, got {len(volts)}")
        uv = [_microvolts(v) for v in volts]
        line = frame("D," + ",".join([str(self.seq)] + [str(u) for u in uv]))
        self.seq = (self.seq + 1) % 65536
        return line


def _microvolts(v: float) -> int:
    if not math.isfinite(v):
        return FULL_SCALE_UV if v > 0 else -FULL_SCALE_UV
    return int(min(max(round(v * 1e6), -FULL_SCALE_UV), FULL_SCALE_UV))


class WorldVoltages:
    """The simulated bench's strain sensor behind the ADC: ``wrench_source`` (a
    :class:`sim.emulators.force_source.WorldWrench`, whose physics thread or force stream keeps the World following
    the emulated stage in time) owns the World; the voltages are its strain sensor's newest
    reading (the ADC never advances the World itself)."""

    def __init__(self, wrench_source: Any) -> None:
        self.source = wrench_source

    def __call__(self, t: float) -> Sequence[float]:
        self.source.touch(t)
        with self.source.lock:
            return self.source.world.strain_sensor.read().volts


THESIS_EQ_4_2 = {"top": (-0.002618, 0.006711, 0.007023, 3.685), "bottom": (-0.001666, 0.009509, -0.01346, 3.481)}
"""Eq 4.2: v(d) = a·d³ + b·d² + c·d + e (V, d in mm) per fibre, fitted up to 15 mm."""


class HandleVoltages:
    """Without a simulated bench: each fibre's voltage from the emulated stage's position by
    the thesis' eq 4.2 cubics (free space, no sensor noise), the knob held to their 0-15 mm."""

    def __init__(self, stage: Any, channels: Sequence[str] = ("top", "bottom")) -> None:
        unknown = [c for c in channels if c not in THESIS_EQ_4_2]
        if unknown:
            raise ValueError(f"channels: no eq 4.2 for {unknown}")
        self.stage = stage
        self.coeffs = [THESIS_EQ_4_2[c] for c in channels]

    def __call__(self, t: float) -> Sequence[float]:
        self.stage.update(t)
        d_mm = min(max(self.stage.position_m * 1e3, 0.0), 15.0)
        return [((a * d_mm + b) * d_mm + c) * d_mm + e for a, b, c, e in self.coeffs]         # eq 4.2


__all__ = ["StrainAdcDevice", "WorldVoltages", "HandleVoltages", "checksum", "frame", "MAX_LINE", "MAX_BACKLOG"]
