"""OpenCV camera capture and the camera-based tip tracker.

:class:`Camera` grabs frames on a background thread from a device index (``0`` →
``/dev/video0``), a URL (``http://.../stream.mjpg``, ``rtsp://...``) or a video file,
stamps each frame with ``time.monotonic()`` when it arrived (minus a configured
``latency`` for the exposure-to-delivery delay) and keeps only the newest one: a consumer
that falls behind gets the latest frame, never a backlog (older unread frames are counted
in ``dropped``). A newest frame older than ``stale_after`` s, a device that cannot be
opened or a stream that ended is a :class:`~shared.devices.DeviceError`; a lost device or
URL is reopened every ``reconnect_interval`` s. Video files are paced at their frame rate
(or ``fps``) so they stand in for a live camera; ``loop`` replays them.

:class:`CameraTipTracker` runs the slave's frame path (``slave.frame_path``: tip markers, the
tissue's blue disc) on every new frame, on its own thread or in a worker process that opens the
camera itself, and offers the newest result as a ``slave.devices.TipObservation``.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2

from shared.devices import DeviceError, Frame, TipObservation
from slave.frame_path import FrameProcessor, FrameTracker, FrameVisionConfig


@dataclass(frozen=True)
class CaptureConfig:
    source: int | str
    """Device index, URL or video file path."""
    stale_after: float = 0.25
    """The newest frame older than this (s) is a DeviceError."""
    reconnect_interval: float = 0.5
    """Wait between attempts to reopen a lost device, s."""
    open_timeout: float = 2.0
    """The constructor waits this long (s) for the first frame."""
    latency: float = 0.0
    """Exposure-to-delivery delay subtracted from arrival times, s."""
    fps: float | None = None
    """Pacing of video files (None: the file's own rate); live sources run at their rate."""
    loop: bool = False
    """Replay a video file when it ends (otherwise its end is the device going away)."""
    width: int | None = None
    height: int | None = None
    """Requested resolution of a live device (None: the driver's default)."""

    def __post_init__(self) -> None:
        if isinstance(self.source, bool) or not isinstance(self.source, (int, str)) or self.source == "":
            raise ValueError(f"source must be a device index, URL or file path, got {self.source!r}")
        for name in ("stale_after", "reconnect_interval", "open_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"latency must be finite and >= 0, got {self.latency!r}")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be finite and > 0, got {self.fps!r}")

    @property
    def is_file(self) -> bool:
        return isinstance(self.source, str) and "://" not in self.source


class Camera:
    """Background-grabbing OpenCV capture; see the module docstring."""

    def __init__(self, config: CaptureConfig) -> None:
        self.config = config
        if config.is_file and not Path(str(config.source)).is_file():
            raise DeviceError(f"camera {config.source}: no such video file")
        self._lock = threading.Lock()
        self._new = threading.Condition(self._lock)
        self._closed = threading.Event()
        self._frame: Frame | None = None
        self._consumed = -1
        self._error: str | None = None
        self._ended = False
        self.frames = 0
        self.dropped = 0
        self.reconnects = 0
        self._thread = threading.Thread(target=self._run, name=f"camera:{config.source}", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + config.open_timeout
        with self._new:
            while self._frame is None and time.monotonic() < deadline and not self._ended:
                self._new.wait(timeout=max(0.0, deadline - time.monotonic()))
            ok, error = self._frame is not None, self._error
        if not ok:
            self.close()
            raise DeviceError(f"camera {config.source}: no frame within {config.open_timeout} s"
                              + (f" ({error})" if error else ""))

    def latest(self) -> Frame:
        """The newest frame; DeviceError when it is stale or the source is gone."""
        with self._lock:
            frame, error = self._frame, self._error
            if frame is not None:
                self._consumed = frame.index
        now = time.monotonic()
        if frame is None or now - frame.stamp > self.config.stale_after + self.config.latency:
            age = "no frame" if frame is None else f"newest frame {now - frame.stamp:.2f} s old"
            raise DeviceError(f"camera {self.config.source}: {age}" + (f" ({error})" if error else ""))
        return frame

    def wait_frame(self, after_index: int, timeout: float) -> Frame | None:
        """Block until a frame newer than ``after_index`` arrives (None on timeout)."""
        deadline = time.monotonic() + timeout
        with self._new:
            while (self._frame is None or self._frame.index <= after_index) and not self._closed.is_set():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._new.wait(remaining)
            if self._frame is None or self._frame.index <= after_index:
                return None
            self._consumed = self._frame.index
            return self._frame

    def close(self) -> None:
        self._closed.set()
        with self._new:
            self._new.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> "Camera":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- grab thread ------------------------------------------------------------------
    def _open(self) -> cv2.VideoCapture | None:
        cfg = self.config
        cap = cv2.VideoCapture(cfg.source) if isinstance(cfg.source, int) else cv2.VideoCapture(cfg.source, cv2.CAP_ANY)
        if not cap.isOpened():
            cap.release()
            return None
        if not cfg.is_file:
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the driver's queue would hand out old frames
            if cfg.width:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, cfg.width)
            if cfg.height:
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, cfg.height)
        return cap

    def _set_error(self, message: str | None) -> None:
        with self._lock:
            self._error = message

    def _run(self) -> None:
        cfg = self.config
        cap: cv2.VideoCapture | None = None
        period = 0.0
        next_t = time.monotonic()
        index = 0
        while not self._closed.is_set():
            if cap is None:
                cap = self._open()
                if cap is None:
                    self._set_error("cannot open the source")
                    self._closed.wait(cfg.reconnect_interval)
                    continue
                if index:
                    self.reconnects += 1
                if cfg.is_file:
                    rate = cfg.fps or cap.get(cv2.CAP_PROP_FPS) or 30.0
                    period = 1.0 / rate
                next_t = time.monotonic()
            ok, image = cap.read()
            if not ok or image is None:
                cap.release()
                cap = None
                if cfg.is_file and not cfg.loop:
                    with self._new:
                        self._error, self._ended = "end of the video file", True
                        self._new.notify_all()
                    return
                self._set_error("stream lost")
                continue  # reopen at once; a source that stays away is retried at reconnect_interval
            if period:
                delay = next_t - time.monotonic()
                if delay > 0:
                    self._closed.wait(delay)
                next_t = max(next_t + period, time.monotonic() - period)
            stamp = time.monotonic() - cfg.latency
            if image.ndim == 2:
                image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
            with self._new:
                if self._frame is not None and self._frame.index > self._consumed:
                    self.dropped += 1
                self._frame = Frame(image=image, stamp=stamp, index=index)
                self._error = None
                self.frames += 1
                self._new.notify_all()
            index += 1
        if cap is not None:
            cap.release()


class CameraTipTracker(FrameTracker):
    """``slave.devices.TipTracker`` on a :class:`Camera`: the slave's frame path
    (:class:`slave.frame_path.FrameTracker`) in a worker, per frame.

    ``camera``: an open :class:`Camera` (the vision on a thread of this process), or its
    :class:`CaptureConfig` (the camera is opened in a worker process, which decodes and
    measures the frames: the vision never holds the control thread's interpreter lock; the
    constructor waits up to ``open_timeout`` for its first frame and raises DeviceError as
    :class:`Camera` does).

    ``mm_per_px`` and ``base_px`` are the camera calibration. The tip pose is the distal
    marker's centroid moved ``tip_offset`` (m) further along the marker axis (the marker-to-tip-end
    distance of the catheter), with ``phi`` the marker axis angle. With ``tissue_axis`` (rad, the
    tissue's motion axis) the tissue's blue disc is tracked too and reported as
    ``TipObservation.tissue``, as on the simulated bench. A pose older than the camera's
    ``stale_after`` (vision behind) is not handed out.
    """

    def __init__(self, camera: Camera | CaptureConfig, mm_per_px: float, base_px: tuple[float, float],
                 tip_offset: float = 0.0, tissue_axis: float | None = None, centerline: bool = False,
                 processors: Sequence[FrameProcessor] = ()) -> None:
        in_process = isinstance(camera, CaptureConfig)
        self.camera: Camera | None = None if in_process else camera
        self.capture: CaptureConfig = camera if in_process else camera.config
        vision = FrameVisionConfig(mm_per_px=float(mm_per_px), base_px=tuple(base_px),
                                   tip_offset=float(tip_offset), tissue_axis=tissue_axis, centerline=centerline)
        if in_process:
            capture = self.capture
            super().__init__(None, vision, processors=processors, threaded=True, backend="process",
                             open_source=lambda: Camera(capture))
            self._wait_first()
        else:
            super().__init__(camera, vision, processors=processors, threaded=True)

    def _wait_first(self) -> None:
        """Wait for the worker's first frame (its camera opened), or raise DeviceError."""
        deadline = time.monotonic() + self.capture.open_timeout + FIRST_FRAME_SLACK_S
        while self.last_result is None:
            try:
                super().latest()
            except DeviceError as exc:
                self.close()
                raise DeviceError(f"camera {self.capture.source}: {exc}") from None
            if time.monotonic() > deadline:
                self.close()
                raise DeviceError(f"camera {self.capture.source}: no frame from the vision worker "
                                  f"within {self.capture.open_timeout + FIRST_FRAME_SLACK_S:.1f} s")
            time.sleep(0.01)

    def close(self) -> None:
        """Stop the vision worker, then the camera it reads."""
        super().close()
        if self.camera is not None:
            self.camera.close()

    def latest(self) -> TipObservation | None:
        obs = super().latest()
        cfg = self.capture
        if obs is not None and time.monotonic() - obs.stamp > cfg.stale_after + cfg.latency:
            return None  # vision is behind: no fresh pose
        return obs


FIRST_FRAME_SLACK_S = 3.0
"""Start-up of the vision worker beyond the camera's own open timeout (s): the fork and its
first frame's vision."""
