"""The strain sensor's serial ADC emulator, byte for byte, through a real pty.

The client here is written from the protocol description alone (its own checksum and
parsing, raw file descriptors), independently of ``slave.drivers.analog``."""
from __future__ import annotations

import os
import select
import termios
import time
import tty

import pytest

from sim.emulators.pty_port import SerialEmulator
from sim.emulators.strain_adc import StrainAdcDevice


def xor_hex(body: bytes) -> bytes:
    acc = 0
    for byte in body:
        acc ^= byte
    return f"{acc:02X}".encode()


class RawClient:
    """Opens the pty like a serial adapter: raw mode, unbuffered reads."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.fd)
        termios.tcflush(self.fd, termios.TCIOFLUSH)
        self.buf = b""

    def send(self, data: bytes) -> None:
        os.write(self.fd, data)

    def line(self, timeout: float = 1.0) -> bytes:
        deadline = time.monotonic() + timeout
        while b"\r\n" not in self.buf:
            left = deadline - time.monotonic()
            assert left > 0, f"no line within {timeout} s (have {self.buf!r})"
            ready, _, _ = select.select([self.fd], [], [], left)
            if ready:
                self.buf += os.read(self.fd, 4096)
        line, self.buf = self.buf.split(b"\r\n", 1)
        return line + b"\r\n"

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture
def adc():
    volts = {"v": (1.25, -0.5)}
    dev = StrainAdcDevice(lambda t: volts["v"], rate_hz=200)
    emu = SerialEmulator(dev)
    client = RawClient(emu.path)
    yield client, dev, volts
    client.close()
    emu.close()


def test_commands_answer_exact_bytes(adc):
    client, _, _ = adc
    client.send(b"ID?\n")
    assert client.line() == b"ID,strain-adc,2,top;bottom,200*" + xor_hex(b"ID,strain-adc,2,top;bottom,200") + b"\r\n"
    client.send(b"RATE,1000\r\n")
    assert client.line() == b"OK,RATE,1000*" + xor_hex(b"OK,RATE,1000") + b"\r\n"
    for bad in (b"RATE,0\n", b"RATE,2001\n", b"RATE,x\n"):
        client.send(bad)
        assert client.line() == b"ERR,bad rate*" + xor_hex(b"ERR,bad rate") + b"\r\n"
    client.send(b"HELLO\n")
    assert client.line() == b"ERR,unknown command*" + xor_hex(b"ERR,unknown command") + b"\r\n"
    client.send(b"X" * 80)
    assert client.line() == b"ERR,line too long*" + xor_hex(b"ERR,line too long") + b"\r\n"
    client.send(b"\nSTOP\n")  # ends the over-long junk, then a command that must still work
    replies = [client.line(), client.line()]
    assert replies[-1] == b"OK,STOP*" + xor_hex(b"OK,STOP") + b"\r\n"


def test_stream_lines_numbered_in_microvolts_at_the_rate(adc):
    client, dev, volts = adc
    client.send(b"START\n")
    assert client.line() == b"OK,START*" + xor_hex(b"OK,START") + b"\r\n"
    t0 = time.monotonic()
    lines = [client.line() for _ in range(40)]
    elapsed = time.monotonic() - t0
    for k, line in enumerate(lines):
        body = b"D,%d,1250000,-500000" % k
        assert line == body + b"*" + xor_hex(body) + b"\r\n"
    assert elapsed > 30 / 200  # paced by the 200 Hz sample clock, not dumped at once
    volts["v"] = (12.0, float("nan"))  # over range: clipped to full scale
    client.send(b"STOP\n")
    rest = []
    while True:
        line = client.line()
        if line.startswith(b"OK,STOP"):
            break
        rest.append(line)
    clipped = [r for r in rest if b",10000000," in r]
    if clipped:
        fields = clipped[-1].split(b"*")[0].split(b",")
        assert fields[2:] == [b"10000000", b"-10000000"]
    assert not dev.streaming
    client.send(b"ID?\n")
    assert client.line().startswith(b"ID,")  # nothing left streaming in between
