"""Zaber binary emulator, driven by Zaber's own zaber-motion library over a real pty."""
from __future__ import annotations

import os
import struct
import time

import pytest

from sim.emulators.pty_port import SerialEmulator
from sim.emulators.stage import StageModel, StageSpec
from sim.emulators.zaber_binary import ZaberBinaryDevice

zb = pytest.importorskip("zaber_motion.binary")
from zaber_motion.binary import CommandCode  # noqa: E402
from zaber_motion import exceptions as zb_exceptions  # noqa: E402
from zaber_motion.dto.binary.error_code import ErrorCode  # noqa: E402

SPEC = StageSpec()


@pytest.fixture(scope="module")
def bench():
    device = ZaberBinaryDevice(StageModel(SPEC, time.monotonic()))
    emulator = SerialEmulator(device)
    connection = zb.Connection.open_serial_port(emulator.path)
    yield device, emulator, connection
    connection.close()
    emulator.close()


def command(connection, code, data=0, timeout=2.0, check_errors=True):
    return connection.generic_command(1, code, data, timeout=timeout, check_errors=check_errors)


def test_move_absolute_replies_on_completion_with_final_position(bench):
    device, _, connection = bench
    reply = command(connection, CommandCode.MOVE_ABSOLUTE, 12_345)
    assert (reply.device_address, reply.command, reply.data) == (1, 20, 12_345)
    assert command(connection, CommandCode.RETURN_CURRENT_POSITION).data == 12_345
    assert round(device.stage.position) == 12_345  # the carriage really is there


def test_move_relative_and_status(bench):
    _, _, connection = bench
    start = command(connection, CommandCode.RETURN_CURRENT_POSITION).data
    reply = command(connection, CommandCode.MOVE_RELATIVE, -2_000)
    assert reply.data == start - 2_000
    assert command(connection, CommandCode.RETURN_STATUS).data == 0  # idle


def test_settings_round_trip_through_return_setting(bench):
    device, _, connection = bench
    assert command(connection, CommandCode.SET_TARGET_SPEED, 1_000).data == 1_000
    assert command(connection, CommandCode.RETURN_SETTING, 42).data == 1_000
    assert device.stage.speed == pytest.approx(1_000 * 9.375)  # T-Series speed unit
    assert command(connection, CommandCode.SET_ACCELERATION, 20).data == 20
    assert device.stage.accel == pytest.approx(20 * 11_250)
    command(connection, CommandCode.SET_TARGET_SPEED, 2_133)


def raw_exchange(emulator, packet: bytes, timeout: float = 2.0) -> tuple[int, int, int]:
    """Write one packet through a second opener of the pty and read one 6-byte reply."""
    fd = os.open(emulator.path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, packet)
        deadline, buf = time.monotonic() + timeout, b""
        while len(buf) < 6 and time.monotonic() < deadline:
            buf += os.read(fd, 6 - len(buf))
    finally:
        os.close(fd)
    return struct.unpack("<BBi", buf)


def test_unknown_command_gets_error_reply(bench):
    _, _, connection = bench
    # a command a linear stage does not have (force control belongs to other products)
    reply = command(connection, CommandCode.FORCE_ABSOLUTE, 10, check_errors=False)
    assert (reply.command, reply.data) == (255, ErrorCode.COMMAND_INVALID.value)
    with pytest.raises(zb_exceptions.BinaryCommandFailedException):
        command(connection, CommandCode.FORCE_ABSOLUTE, 10)


def test_raw_unknown_command_and_broadcast():
    # own emulator: nobody else may read replies off this pty
    with SerialEmulator(ZaberBinaryDevice(StageModel(SPEC, time.monotonic()))) as emulator:
        assert raw_exchange(emulator, struct.pack("<BBi", 1, 99, 0)) == (1, 255, 64)  # no device defines 99
        assert raw_exchange(emulator, struct.pack("<BBi", 0, 55, 42)) == (1, 55, 42)  # broadcast


@pytest.mark.parametrize("code, data, error", [
    (CommandCode.MOVE_ABSOLUTE, SPEC.max_position + 1, ErrorCode.ABSOLUTE_POSITION_INVALID),
    (CommandCode.MOVE_ABSOLUTE, -5, ErrorCode.ABSOLUTE_POSITION_INVALID),
    (CommandCode.MOVE_RELATIVE, 10 * SPEC.max_position, ErrorCode.RELATIVE_POSITION_INVALID),
    (CommandCode.SET_TARGET_SPEED, 0, ErrorCode.SPEED_INVALID),
    (CommandCode.SET_TARGET_SPEED, 2**31 - 1, ErrorCode.SPEED_INVALID),
    (CommandCode.SET_ACCELERATION, -1, ErrorCode.ACCELERATION_INVALID),
    (CommandCode.RETURN_SETTING, 200, ErrorCode.SETTING_INVALID),
])
def test_out_of_range_values_get_the_protocol_error(bench, code, data, error):
    _, _, connection = bench
    before = command(connection, CommandCode.RETURN_CURRENT_POSITION).data
    reply = command(connection, code, data, check_errors=False)
    assert (reply.command, reply.data) == (255, error.value)
    assert command(connection, CommandCode.RETURN_CURRENT_POSITION).data == before  # nothing moved


def test_garbage_and_partial_packets_do_not_break_framing(bench):
    device, emulator, connection = bench
    # a second writer on the same pty injects noise, as a glitching cable would
    fd = os.open(emulator.path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, b"\x07\x01\x02")      # half a packet, then silence
        time.sleep(0.15)                    # > packet timeout: the device drops it
        os.write(fd, bytes(range(7, 7 + 6 * 5)))  # whole packets for devices 7..31: ignored
        time.sleep(0.05)
    finally:
        os.close(fd)
    assert device.stats.dropped_bytes >= 3
    reply = command(connection, CommandCode.ECHO_DATA, -123_456)
    assert (reply.command, reply.data) == (55, -123_456)


def test_broadcast_through_zaber_motion(bench):
    _, _, connection = bench
    reply = connection.generic_command(0, CommandCode.ECHO_DATA, 42, timeout=2.0)
    assert (reply.device_address, reply.command, reply.data) == (1, 55, 42)


def test_stop_preempts_a_move_and_replies_with_where_it_stopped(bench):
    device, _, connection = bench
    command(connection, CommandCode.SET_TARGET_SPEED, 1_000)  # 9375 microsteps/s
    command(connection, CommandCode.MOVE_ABSOLUTE, 0)
    connection.generic_command_no_response(1, CommandCode.MOVE_ABSOLUTE, SPEC.max_position)
    time.sleep(0.1)
    reply = command(connection, CommandCode.STOP)
    assert reply.command == 23
    assert 0 < reply.data < SPEC.max_position  # stopped mid-travel; the move never replied
    assert command(connection, CommandCode.RETURN_CURRENT_POSITION).data == reply.data
    command(connection, CommandCode.SET_TARGET_SPEED, 2_133)


def test_home_returns_to_zero(bench):
    _, _, connection = bench
    command(connection, CommandCode.MOVE_ABSOLUTE, 3_000)
    reply = command(connection, CommandCode.HOME)
    assert (reply.command, reply.data) == (1, 0)
    assert command(connection, CommandCode.RETURN_CURRENT_POSITION).data == 0
