"""Both Zaber emulators fed random bytes (seeded) keep answering valid commands correctly."""
from __future__ import annotations

import numpy as np

from sim.emulators.stage import X_SERIES_STAGE, StageModel, StageSpec
from sim.emulators.zaber_ascii import ZaberAsciiDevice, frame_command, parse_reply
from sim.emulators.zaber_binary import ZaberBinaryDevice, decode, encode


def test_binary_device_survives_random_bytes_and_answers_after_a_pause():
    rng = np.random.default_rng(1)
    device = ZaberBinaryDevice(StageModel(StageSpec(), 0.0))
    t = 0.0
    replies = []
    for _ in range(2000):
        chunk = rng.integers(0, 256, rng.integers(1, 20), dtype=np.uint8).tobytes()
        t += float(rng.uniform(0.0, 0.01))
        replies += device.feed(chunk, t)
        replies += device.poll(t)
    for reply in replies:  # whatever it said was a well-formed message from device 1
        assert len(reply) == 6 and decode(reply)[0] == 1
    assert any(decode(r)[1] == 255 for r in replies)  # garbage addressed to it got error replies
    t += 1.0  # line quiet: any half packet is dropped; settle any move the noise started
    device.poll(t)
    device.feed(encode(1, 23, 0), t)  # stop whatever the noise set going
    device.poll(t + 5.0)
    t += 5.0
    position = round(device.stage.position)
    assert device.feed(encode(1, 60, 0), t) == [encode(1, 60, position)]
    assert device.feed(encode(1, 55, 77), t) == [encode(1, 55, 77)]


def test_ascii_device_survives_random_bytes_and_answers_the_next_command():
    rng = np.random.default_rng(2)
    device = ZaberAsciiDevice(StageModel(X_SERIES_STAGE, 0.0))
    alphabet = np.frombuffer(b"/@: 0123456789abcdefghijklmnopqrstuvwxyz.-\r\n\b\x7f\x00\xff", dtype=np.uint8)
    t = 0.0
    for _ in range(3000):
        n = int(rng.integers(1, 30))
        chunk = (alphabet[rng.integers(0, len(alphabet), n)] if rng.random() < 0.7
                 else rng.integers(0, 256, n, dtype=np.uint8)).tobytes()
        t += 0.001
        for line in device.feed(chunk, t):
            assert line.startswith(b"@01 ") and line.endswith(b"\r\n")
        device.poll(t)
    device.feed(b"\n", t)  # end whatever half command the noise left
    (reply,) = device.feed(frame_command("1 1 07 get pos"), t)
    parsed = parse_reply(reply)
    assert (parsed.flag, parsed.message_id, parsed.device) == ("OK", 7, 1)
    assert int(parsed.data) == round(device.stage.position)
