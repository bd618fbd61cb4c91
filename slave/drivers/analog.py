"""Analog-voltage sources for the optical strain sensor, as a ``slave.devices.AnalogSource``.

Two backends behind the one interface:

* :class:`SerialAdc` — a USB microcontroller ADC streaming text lines over a serial port
  (pyserial). Protocol: the host sends ``STOP``, ``ID?`` (the reply names the channels),
  ``RATE,<hz>`` and ``START``, one per line; the device answers ``OK,...``/``ERR,...`` and then
  streams ``D,<seq>,<uV>,<uV>...`` lines. Every device line ends in ``*HH\\r\\n``, ``HH`` the
  XOR of the bytes before ``*``. A line whose checksum fails is counted and dropped; a jump in
  ``seq`` (modulo 65536) counts the samples lost. A reader thread keeps the newest sample,
  stamped on ``time.monotonic()`` when its line arrived.
* :class:`NidaqSource` — an NI DAQ card (PCI-6224, USB-6001, ...) through NI's ``nidaqmx``
  package (the optional extra ``catheter-teleop[daq]`` and NI's own driver): a hardware-timed
  continuous acquisition on the physical channels given, the newest sample per ``read()``.

Either raises :class:`~slave.devices.DeviceError` when the source is gone: the port or card
failed, or no sample has arrived for ``stale_after`` seconds while streaming.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

from shared.analog import AnalogSample
from slave.devices import DeviceError


def checksum(body: bytes) -> int:
    """XOR of the bytes of ``body`` (the device's line checksum)."""
    x = 0
    for b in body:
        x ^= b
    return x


def split_line(line: bytes) -> list[str] | None:
    """The comma-separated fields of a device line with a valid ``*HH`` checksum, else None."""
    text = line.rstrip(b"\r\n")
    body, star, cc = text.rpartition(b"*")
    if not star or len(cc) != 2:
        return None
    try:
        if int(cc, 16) != checksum(body):
            return None
        return body.decode("ascii").split(",")
    except (ValueError, UnicodeDecodeError):
        return None


@dataclass(frozen=True)
class SerialAdcConfig:
    """Where the ADC is and how to run it."""

    port: str
    rate_hz: int = 500
    """Samples per second asked of the device (1-2000)."""
    channels: tuple[str, ...] | None = None
    """Channel names expected in the device's ``ID?`` reply (None: take what it says)."""
    baud: int = 115200
    reply_timeout: float = 1.0
    """How long to wait for a command's reply, s."""
    stale_after: float = 0.1
    """No sample for this long while streaming → DeviceError, s."""


class SerialAdc:
    """Serial line-protocol ADC (see the module docstring)."""

    def __init__(self, config: SerialAdcConfig, serial_factory: Any = None) -> None:
        import serial
        if not (isinstance(config.rate_hz, int) and 1 <= config.rate_hz <= 2000):
            raise ValueError(f"rate_hz must be an integer 1-2000, got {config.rate_hz!r}")
        self.config = config
        factory = serial_factory or serial.Serial
        try:
            self._ser = factory(config.port, baudrate=config.baud, timeout=0.02)
        except (OSError, serial.SerialException) as exc:
            raise DeviceError(f"strain ADC: cannot open {config.port}: {exc}") from None
        self._buf = b""
        self._lock = threading.Lock()
        self._latest: AnalogSample | None = None
        self._last_seq: int | None = None
        self._error: str | None = None
        self._closed = False
        self.bad_lines = 0
        """Lines dropped for a bad checksum or an unparsable field."""
        self.lost = 0
        """Samples the device numbered but that never arrived (seq gaps)."""
        self.samples = 0
        try:
            self._command("STOP", "OK,STOP", flush=True)
            ident = self._command("ID?", "ID")
            if len(ident) < 5 or ident[1] != "strain-adc" or not ident[2].isdigit():
                raise DeviceError(f"strain ADC: unexpected identity {','.join(ident)!r}")
            self.channels = tuple(ident[3].split(";"))
            if len(self.channels) != int(ident[2]):
                raise DeviceError(f"strain ADC: identity names {len(self.channels)} channels, says {ident[2]}")
            if config.channels is not None and tuple(config.channels) != self.channels:
                raise DeviceError(f"strain ADC: channels {self.channels} where {tuple(config.channels)} were expected")
            self._command(f"RATE,{config.rate_hz}", "OK,RATE")
            self._command("START", "OK,START")
        except BaseException:
            self._ser.close()
            raise
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._reader, name=f"strain-adc:{config.port}", daemon=True)
        self._thread.start()

    # -- AnalogSource ---------------------------------------------------------------------
    def read(self) -> AnalogSample | None:
        if self._closed:
            raise DeviceError("strain ADC closed")
        with self._lock:
            err, latest = self._error, self._latest
        if err is not None:
            raise DeviceError(f"strain ADC: {err}")
        now = time.monotonic()
        last = latest.stamp if latest is not None else self._started
        if now - last > self.config.stale_after:
            raise DeviceError(f"strain ADC: no sample for {now - last:.3f} s")
        return latest

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._thread.join(timeout=1.0)
        try:
            self._ser.write(b"STOP\n")
        except Exception:
            pass
        self._ser.close()

    # -- internals ------------------------------------------------------------------------
    def _lines(self) -> list[bytes]:
        data = self._ser.read(max(1, self._ser.in_waiting))
        if not data:
            return []
        self._buf += data
        *lines, self._buf = self._buf.split(b"\n")
        if len(self._buf) > 256:  # no terminator in sight: noise
            self._buf = b""
            self.bad_lines += 1
        return lines

    def _command(self, text: str, expect: str, flush: bool = False) -> list[str]:
        """Send ``text``; the fields of the reply starting with ``expect`` (data lines are
        skipped). DeviceError on an ``ERR`` reply or a timeout."""
        if flush:
            self._ser.reset_input_buffer()
        self._ser.write(text.encode("ascii") + b"\n")
        deadline = time.monotonic() + self.config.reply_timeout
        want = expect.split(",")
        while time.monotonic() < deadline:
            for line in self._lines():
                fields = split_line(line)
                if fields is None or fields[0] == "D":
                    continue
                if fields[0] == "ERR":
                    raise DeviceError(f"strain ADC refused {text!r}: {','.join(fields[1:])}")
                if fields[:len(want)] == want:
                    return fields
        raise DeviceError(f"strain ADC: no reply to {text!r} within {self.config.reply_timeout} s")

    def _reader(self) -> None:
        n = len(self.channels)
        while not self._closed:
            try:
                lines = self._lines()
            except Exception as exc:  # the port went away
                with self._lock:
                    self._error = f"read failed: {exc}"
                return
            now = time.monotonic()
            for line in lines:
                fields = split_line(line)
                if fields is None:
                    self.bad_lines += 1
                    continue
                if fields[0] != "D":
                    continue
                try:
                    if len(fields) != n + 2:
                        raise ValueError
                    seq = int(fields[1])
                    volts = tuple(int(f) * 1e-6 for f in fields[2:])
                except ValueError:
                    self.bad_lines += 1
                    continue
                if self._last_seq is not None:
                    self.lost += (seq - self._last_seq - 1) % 65536
                self._last_seq = seq
                self.samples += 1
                with self._lock:
                    self._latest = AnalogSample(volts=volts, stamp=now)


@dataclass(frozen=True)
class NidaqConfig:
    """NI-DAQmx acquisition: physical channels (``Dev1/ai0``, ...) named like the fibres."""

    physical_channels: tuple[str, ...] = ("Dev1/ai0", "Dev1/ai1")
    channels: tuple[str, ...] = ("top", "bottom")
    rate_hz: float = 1000.0
    v_min: float = -10.0
    v_max: float = 10.0
    stale_after: float = 0.1


def nidaqmx_available() -> str | None:
    """None when NI-DAQmx can be used here, else the reason it cannot."""
    try:
        import nidaqmx
        import nidaqmx.system
    except ImportError:
        return "the nidaqmx package is not installed (pip install 'catheter-teleop[daq]')"
    try:
        nidaqmx.system.System.local().driver_version
    except Exception as exc:  # the package without NI's driver underneath
        return f"the NI-DAQmx driver is not installed ({type(exc).__name__}: {exc})"
    return None


class NidaqSource:
    """NI DAQ card through ``nidaqmx``: continuous hardware-timed acquisition."""

    def __init__(self, config: NidaqConfig) -> None:
        reason = nidaqmx_available()
        if reason is not None:
            raise DeviceError(f"NI-DAQmx: {reason}")
        if len(config.physical_channels) != len(config.channels) or not config.channels:
            raise ValueError("physical_channels and channels must name the same, non-zero number of channels")
        import nidaqmx
        from nidaqmx.constants import AcquisitionType
        self.config = config
        self.channels = tuple(config.channels)
        self._closed = False
        try:
            self._task = nidaqmx.Task()
            for phys in config.physical_channels:
                self._task.ai_channels.add_ai_voltage_chan(phys, min_val=config.v_min, max_val=config.v_max)
            self._task.timing.cfg_samp_clk_timing(config.rate_hz, sample_mode=AcquisitionType.CONTINUOUS,
                                                  samps_per_chan=int(config.rate_hz))
            self._task.start()
        except Exception as exc:
            raise DeviceError(f"NI-DAQmx: cannot start the acquisition: {exc}") from None
        self._latest: AnalogSample | None = None
        self._started = time.monotonic()

    def read(self) -> AnalogSample | None:
        if self._closed:
            raise DeviceError("NI-DAQmx source closed")
        import nidaqmx
        try:
            avail = self._task.in_stream.avail_samp_per_chan
            if avail > 0:
                data = self._task.read(number_of_samples_per_channel=avail)
                cols = data if len(self.channels) > 1 else [data]
                self._latest = AnalogSample(volts=tuple(float(c[-1]) for c in cols), stamp=time.monotonic())
        except nidaqmx.DaqError as exc:
            raise DeviceError(f"NI-DAQmx: {exc}") from None
        last = self._latest.stamp if self._latest is not None else self._started
        if time.monotonic() - last > self.config.stale_after:
            raise DeviceError(f"NI-DAQmx: no sample for {time.monotonic() - last:.3f} s")
        return self._latest

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._task.close()
            except Exception:
                pass


__all__ = ["SerialAdc", "SerialAdcConfig", "NidaqSource", "NidaqConfig", "nidaqmx_available", "split_line", "checksum"]
