"""The emulated bench camera's MJPEG stream (sim.emulators.video) read by the slave's camera
driver through OpenCV: frames are served no earlier than the configured latency after their
exposure, so a driver told that latency stamps them no later than their exposure."""
from __future__ import annotations

import time

import numpy as np
import pytest

from sim.emulators.video import MjpegStream
from slave.drivers.camera import Camera, CaptureConfig

BITS = 12
BLOCK = 32  # px: wide enough that JPEG keeps each block's black or white


def _coded(n: int) -> np.ndarray:
    """A grey frame whose top row of blocks spells ``n`` in binary."""
    img = np.full((240, 480, 3), 180, np.uint8)
    for b in range(BITS):
        img[:BLOCK, b * BLOCK:(b + 1) * BLOCK] = 255 if (n >> b) & 1 else 0
    return img


def _decode(img: np.ndarray) -> int:
    return sum(1 << b for b in range(BITS) if img[BLOCK // 2, b * BLOCK + BLOCK // 2].mean() > 128)


@pytest.mark.parametrize("latency_s", [0.0, 0.08])
def test_frames_are_served_no_earlier_than_the_latency_after_their_exposure(latency_s):
    exposed: dict[int, float] = {}

    def render() -> tuple[np.ndarray, float]:  # a source that knows when it sampled, as the bench's
        n = len(exposed) + 1
        exposed[n] = time.monotonic()
        return _coded(n), exposed[n]

    stream = MjpegStream(render, fps=30.0, latency_s=latency_s)
    camera = Camera(CaptureConfig(source=stream.url, latency=latency_s, stale_after=1.0))
    try:
        stamps, last = {}, -1
        deadline = time.monotonic() + 10.0
        while len(stamps) < 20 and time.monotonic() < deadline:
            frame = camera.wait_frame(last, 1.0)
            if frame is None:
                continue
            last = frame.index
            stamps[_decode(frame.image)] = frame.stamp
    finally:
        camera.close()
        stream.close()
    assert len(stamps) >= 20
    assert set(stamps) <= set(exposed)  # every frame read back is one that was rendered
    early = {n: exposed[n] - s for n, s in stamps.items() if s < exposed[n] - 1e-3}
    assert not early, f"frames stamped before their exposure (s early): {early}"


@pytest.mark.parametrize("latency_s", [-0.01, float("nan"), 2.0])
def test_a_latency_out_of_range_is_refused(latency_s):
    with pytest.raises(ValueError, match="latency_s"):
        MjpegStream(lambda: _coded(0), latency_s=latency_s)
