"""Net F/T RDT emulator over real UDP sockets on loopback, with a raw RDT client."""
from __future__ import annotations

import socket
import struct
import time

import pytest

from sim.emulators.force_source import ConstantWrench, SpringWall
from sim.emulators.netft import RECORD, NetFTConfig, NetFTEmulator, request
from sim.emulators.stage import StageModel, StageSpec


@pytest.fixture
def client():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.5)
    yield sock
    sock.close()


def records(sock, n, timeout=2.0):
    out, deadline = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        try:
            data = sock.recv(100)
        except socket.timeout:
            break
        out.append(RECORD.unpack(data))
    return out


def test_counted_stream_sends_exactly_that_many_records_in_counts(client):
    with NetFTEmulator(ConstantWrench((0.25, -0.5, 1.0, 0.001, 0.0, -0.002)),
                       config=NetFTConfig(counts_per_force=1e6, counts_per_torque=1e6, rate_hz=500)) as emu:
        client.sendto(request(0x0002, 5), emu.address)
        got = records(client, 10, timeout=0.5)
    assert len(got) == 5
    sequences = [r[0] for r in got]
    assert sequences == list(range(sequences[0], sequences[0] + 5))
    assert all(r[2] == 0 for r in got)
    assert got[0][3:] == (250_000, -500_000, 1_000_000, 1_000, 0, -2_000)


def test_garbage_requests_are_ignored_and_streaming_still_works(client):
    with NetFTEmulator(ConstantWrench((0.1, 0, 0, 0, 0, 0)), config=NetFTConfig(rate_hz=500)) as emu:
        client.sendto(b"\x00" * 3, emu.address)                       # too short
        client.sendto(struct.pack(">HHI", 0xBEEF, 2, 0), emu.address)  # wrong header
        client.sendto(b"x" * 500, emu.address)                        # too long
        client.sendto(struct.pack(">HHI", 0x1234, 0x7777, 0), emu.address)  # unknown command
        with pytest.raises(socket.timeout):
            client.recv(100)
        client.sendto(request(0x0002, 3), emu.address)
        assert len(records(client, 3)) == 3
        assert emu.requests_ignored == 4


def test_bias_zeroes_the_present_load_and_stop_ends_the_stream(client):
    source = ConstantWrench((0.3, 0.0, -0.2, 0, 0, 0))
    with NetFTEmulator(source, config=NetFTConfig(rate_hz=500)) as emu:
        client.sendto(request(0x0042), emu.address)
        client.sendto(request(0x0002, 1), emu.address)  # requests are served in order: after the bias
        assert records(client, 1)[0][3:6] == (0, 0, 0)
        source.values = (0.5, 0.0, -0.2, 0, 0, 0)  # 0.2 N more after the bias
        client.sendto(request(0x0002, 2), emu.address)
        got = records(client, 2)
        assert got[0][3:6] == (200_000, 0, 0)
        client.sendto(request(0x0002, 0), emu.address)
        assert len(records(client, 3)) == 3
        client.sendto(request(0x0000), emu.address)
        time.sleep(0.05)
        while True:  # drain what was in flight
            try:
                client.settimeout(0.05)
                client.recv(100)
            except socket.timeout:
                break
        with pytest.raises(socket.timeout):
            client.recv(100)


def test_invalid_source_values_set_the_error_status(client):
    with NetFTEmulator(ConstantWrench((float("nan"), 0, 0, 0, 0, 0)), config=NetFTConfig(rate_hz=500)) as emu:
        client.sendto(request(0x0002, 1), emu.address)
        (record,) = records(client, 1)
    assert record[2] & 0x8000_0000


def test_spring_wall_follows_the_stage():
    stage = StageModel(StageSpec(start_position=round(0.013 / StageSpec().microstep_m)), now=0.0)
    wall = SpringWall(stage, wall_m=0.012, stiffness=20.0, direction=(0.0, -1.0, 0.0))
    fx, fy, fz, *_ = wall.wrench(0.0)
    assert (fx, fz) == (0.0, 0.0)
    assert fy == pytest.approx(-20.0 * (stage.position_m - 0.012))
    stage.set_position(0, now=0.0)
    assert wall.wrench(0.1)[1] == 0.0
