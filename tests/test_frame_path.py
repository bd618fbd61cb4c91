"""The slave's frame path: vision on a worker thread the loop never waits on, per-frame
processors (the hook for shape-based estimators), failures as DeviceError."""
import math
import threading
import time

import numpy as np
import pytest

from shared.devices import DeviceError, Frame
from sim.config import load_bench_config
from sim.world import World
from slave.devices import TipTracker
from slave.frame_path import FrameTracker, FrameVisionConfig


class Frames:
    """A camera that hands out one rendered image as a new frame every ``period`` s."""

    def __init__(self, image, period=0.01):
        self.image, self.period, self.t0 = image, period, time.monotonic()
        self.gone = False

    def latest(self):
        if self.gone:
            raise DeviceError("camera unplugged")
        k = int((time.monotonic() - self.t0) / self.period)
        return Frame(self.image, self.t0 + k * self.period, k)

    def close(self):
        pass


@pytest.fixture(scope="module")
def setup():
    cfg = load_bench_config()
    w = World(cfg, seed=0, handle0=0.017)
    img, truth = w.render()
    cam = cfg.camera
    axis = math.atan2(cfg.tissue.normal[1], cfg.tissue.normal[0])
    vision = FrameVisionConfig(cam.mm_per_px, cam.base_px,
                               tip_offset=cfg.catheter.tip_length - cfg.catheter.marker_offsets[1], tissue_axis=axis)
    return img, truth, vision


def test_worker_measures_frames_and_calls_every_processor(setup):
    img, truth, vision = setup
    seen, worker = [], []

    def processor(result):
        seen.append(result.frame.index)
        worker.append(threading.current_thread().name)
    source = Frames(img)
    with FrameTracker(source, vision, processors=[processor]) as tracker:
        assert isinstance(tracker, TipTracker)
        deadline = time.monotonic() + 3.0
        while tracker.processed < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        obs = tracker.latest()                            # the newest result; the vision ran on the worker
    assert obs is not None and np.allclose(obs.tip[:2], truth.tip[:2], atol=0.3e-3)
    assert obs.tissue is not None and obs.tissue_reason is None
    assert len(seen) >= 5 and seen == sorted(set(seen)) and set(worker) == {"frame-path"}


def test_a_failing_processor_or_a_lost_camera_is_a_device_error(setup):
    img, _, vision = setup

    def broken(result):
        raise RuntimeError("estimator bug")
    with FrameTracker(Frames(img), vision, processors=[broken]) as tracker:
        time.sleep(0.2)
        with pytest.raises(DeviceError, match="estimator bug"):
            tracker.latest()
    source = Frames(img)
    with FrameTracker(source, vision, threaded=False) as tracker:
        assert tracker.latest() is not None
        source.gone = True
        with pytest.raises(DeviceError, match="unplugged"):
            tracker.latest()
