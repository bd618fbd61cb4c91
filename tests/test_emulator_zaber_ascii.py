"""Zaber ASCII emulator, driven by Zaber's own zaber-motion library over a real pty."""
from __future__ import annotations

import os
import time

import pytest

from sim.emulators.pty_port import SerialEmulator
from sim.emulators.stage import X_SERIES_STAGE, StageModel
from sim.emulators.zaber_ascii import ZaberAsciiDevice, frame_command, lrc, parse_reply

za = pytest.importorskip("zaber_motion.ascii")
from zaber_motion import exceptions as zm_exceptions  # noqa: E402

SPEC = X_SERIES_STAGE


@pytest.fixture(scope="module")
def bench():
    device = ZaberAsciiDevice(StageModel(SPEC, time.monotonic()))
    emulator = SerialEmulator(device)
    connection = za.Connection.open_serial_port(emulator.path)
    yield device, emulator, connection
    connection.close()
    emulator.close()


def wait_idle(connection, timeout: float = 3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        reply = connection.generic_command("", 1, 1)
        if reply.status == "IDLE":
            return reply
        time.sleep(0.01)
    raise AssertionError("stage still busy")


def test_checksum_matches_zaber_reference_value():
    # the example in Zaber's protocol manual: "01 tools echo" sums to a checksum of 143
    assert lrc(b"01 tools echo") == 143


def test_move_abs_then_read_back_position(bench):
    device, _, connection = bench
    reply = connection.generic_command("move abs 123456", 1, 1)
    assert (reply.reply_flag, reply.status, reply.device_address, reply.axis_number) == ("OK", "BUSY", 1, 1)
    wait_idle(connection)
    reply = connection.generic_command("get pos", 1, 1)
    assert int(reply.data) == 123_456
    assert round(device.stage.position) == 123_456


def test_move_rel_and_settings(bench):
    device, _, connection = bench
    connection.generic_command("set maxspeed 163840", 1, 1)     # 100 000 microsteps/s
    assert device.stage.speed == pytest.approx(100_000)
    assert int(connection.generic_command("get maxspeed", 1, 1).data) == 163_840
    start = int(connection.generic_command("get pos", 1, 1).data)
    connection.generic_command("move rel -23456", 1, 1)
    wait_idle(connection)
    assert int(connection.generic_command("get pos", 1, 1).data) == start - 23_456
    connection.generic_command("set maxspeed 327680", 1, 1)


def test_unknown_command_is_rejected(bench):
    _, _, connection = bench
    reply = connection.generic_command("frobnicate now", 1, 1, check_errors=False)
    assert (reply.reply_flag, reply.data) == ("RJ", "BADCOMMAND")
    with pytest.raises(zm_exceptions.BadCommandException):
        connection.generic_command("frobnicate now", 1, 1)


@pytest.mark.parametrize("text, reason", [
    ("move abs 99999999999", "BADDATA"),
    ("move abs -1", "BADDATA"),
    ("move abs 12.5", "BADDATA"),
    ("move abs lots", "BADDATA"),
    ("move vel 1e12", "BADDATA"),
    ("set maxspeed 0", "BADDATA"),
    ("set accel nan", "BADDATA"),
    ("get nonsense.setting", "BADCOMMAND"),
])
def test_out_of_range_and_malformed_data_are_rejected(bench, text, reason):
    _, _, connection = bench
    before = connection.generic_command("get pos", 1, 1).data
    reply = connection.generic_command(text, 1, 1, check_errors=False)
    assert (reply.reply_flag, reply.data) == ("RJ", reason)
    assert connection.generic_command("get pos", 1, 1).data == before


def test_bad_axis_is_rejected(bench):
    _, _, connection = bench
    reply = connection.generic_command("get pos", 1, 2, check_errors=False)
    assert (reply.reply_flag, reply.data) == ("RJ", "BADAXIS")


def test_move_vel_stop_and_interrupt_warning(bench):
    _, _, connection = bench
    connection.generic_command("move abs 0", 1, 1)
    reply = connection.generic_command("move vel 163840", 1, 1)  # interrupts the move: NI
    assert reply.status == "BUSY"
    time.sleep(0.05)
    reply = connection.generic_command("stop", 1, 1)
    assert reply.warning_flag == "NI"
    wait_idle(connection)
    assert int(connection.generic_command("get pos", 1, 1).data) > 0
    cleared = connection.generic_command("warnings clear", 1, 1)
    assert "NI" in cleared.data
    assert connection.generic_command("", 1, 1).warning_flag == "--"


def test_garbage_partial_lines_and_bad_checksums_are_survived(bench):
    device, emulator, connection = bench
    dropped = device.stats.dropped
    fd = os.open(emulator.path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, b"\x00\xff garbage without a slash\n")
        os.write(fd, b"/1 1 move ab")                     # partial command, abandoned by the next '/'
        os.write(fd, b"/1 1 get pos:00\n")                # wrong checksum: dropped
        os.write(fd, b"/1 1 get \x01pos\n")               # control character: abandoned
        time.sleep(0.05)
    finally:
        os.close(fd)
    assert device.stats.dropped >= dropped + 3
    assert connection.generic_command("get pos", 1, 1).reply_flag == "OK"


def test_home(bench):
    _, _, connection = bench
    connection.generic_command("home", 1, 1)
    wait_idle(connection)
    assert int(connection.generic_command("get pos", 1, 1).data) == 0


def test_raw_framing_echoes_message_id_and_checksum():
    with SerialEmulator(ZaberAsciiDevice(StageModel(SPEC, time.monotonic()))) as emulator:
        fd = os.open(emulator.path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, frame_command("1 1 42 get pos"))
            buf, deadline = b"", time.monotonic() + 2.0
            while not buf.endswith(b"\r\n") and time.monotonic() < deadline:
                buf += os.read(fd, 64)
            os.write(fd, b"/get pos\r\n")  # no address, no id, no checksum: all devices, axis 0
            buf2, deadline = b"", time.monotonic() + 2.0
            while not buf2.endswith(b"\r\n") and time.monotonic() < deadline:
                buf2 += os.read(fd, 64)
        finally:
            os.close(fd)
    assert buf.startswith(b"@01 1 42 OK IDLE -- 0:")
    reply = parse_reply(buf)  # verifies the checksum
    assert (reply.message_id, reply.data) == (42, "0")
    assert buf2 == b"@01 0 OK IDLE -- 0\r\n"
