"""The slave's camera path: frames in, tip and tissue observations out, off the control loop.

A :class:`FrameTracker` reads a camera (:class:`shared.devices.FrameSource`: the OpenCV
driver, or the simulated bench's rendered camera), runs the slave's vision on every new frame
(:func:`observe_frame`: the tip markers, the tissue's blue disc, optionally the centerline) and
offers the newest result as a :class:`shared.devices.TipObservation` (``TipTracker``
interface). In real time (``threaded=True``) the vision runs on a worker thread the control
loop never waits on: ``latest()`` only takes the newest result under a lock, and the
observation's ``stamp`` (exposure time) gives its age. In simulated time (scenarios run faster
than real time, ``threaded=False``) each delivered frame is processed when the loop first asks
for it — what a worker that keeps up would give, without wall-clock threads in a simulation.

Per-frame processors (``processors``) are called on the worker with each frame's
:class:`FrameResult` after the vision, e.g. a shape-based force estimator; an exception in one
is a vision failure (the tracker raises DeviceError, the slave goes to safe hold).
"""
from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from shared.devices import DeviceError, Frame, FrameSource, TipObservation

POLL_S = 0.002
"""Worker poll period for sources that cannot block until a new frame (s): well under a frame."""


@dataclass(frozen=True)
class FrameVisionConfig:
    """What the vision needs to know about the set-up (camera calibration, catheter, tissue)."""

    mm_per_px: float
    base_px: tuple[float, float]
    tip_offset: float = 0.0
    """Distal marker to the distal end of the rigid tip, m (the catheter's geometry)."""
    tissue_axis: float | None = None
    """Direction of the tissue's motion axis (rad, base frame; the contact normal the operator
    gives): the tissue position is the blue disc's centroid along it. None: no tissue tracking."""
    centerline: bool = False
    """Also extract the centerline (``TipObservation.shape``) on every frame."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mm_per_px) and self.mm_per_px > 0):
            raise ValueError(f"mm_per_px must be finite and > 0, got {self.mm_per_px!r}")
        if len(self.base_px) != 2 or not all(math.isfinite(v) for v in self.base_px):
            raise ValueError(f"base_px must be two finite pixel coordinates, got {self.base_px!r}")
        if not math.isfinite(self.tip_offset):
            raise ValueError(f"tip_offset must be finite, got {self.tip_offset!r}")
        if self.tissue_axis is not None and not math.isfinite(self.tissue_axis):
            raise ValueError(f"tissue_axis must be finite or None, got {self.tissue_axis!r}")


@dataclass(frozen=True)
class FrameResult:
    """The vision's outcome for one frame."""

    frame: Frame
    observation: TipObservation | None
    """None when a tip marker is lost (``tip_reason`` says why)."""
    tip_reason: str | None
    tissue_reason: str | None
    """Why there is no tissue position in this frame (None when there is one)."""
    tissue_mm: tuple[float, float] | None = None
    """Centroid of the tissue's blue disc, mm, base frame."""


def observe_frame(frame: Frame, cfg: FrameVisionConfig) -> FrameResult:
    """Run the slave's vision on one frame: tip pose from the red markers, tissue position from
    the blue disc (along ``cfg.tissue_axis``), centerline when asked for."""
    from slave.vision.markers import track_markers_detailed
    from slave.vision.tissue_marker import track_tissue_detailed

    track = track_markers_detailed(frame.image, cfg.mm_per_px, cfg.base_px)
    tissue, tissue_mm, tissue_reason = None, None, "tissue tracking off"
    if cfg.tissue_axis is not None:
        seen = track_tissue_detailed(frame.image, cfg.mm_per_px, cfg.base_px)
        tissue_reason = None if seen.reason is None else seen.reason.value
        if seen.reason is None:
            tissue_mm = seen.marker_mm
            tissue = 1e-3 * (tissue_mm[0] * math.cos(cfg.tissue_axis) + tissue_mm[1] * math.sin(cfg.tissue_axis))
    if track.reason is not None:
        return FrameResult(frame, None, f"tip markers: {track.reason.value}", tissue_reason, tissue_mm)
    phi = math.radians(track.angle_deg)
    x_mm, y_mm = track.distal_mm
    tip = (x_mm * 1e-3 + cfg.tip_offset * math.cos(phi), y_mm * 1e-3 + cfg.tip_offset * math.sin(phi), phi)
    shape = None
    if cfg.centerline:
        from slave.vision.centerline import CenterlineNotFound, extract_centerline
        try:
            line = extract_centerline(frame.image, cfg.mm_per_px, cfg.base_px)
            shape = 1e-3 * np.column_stack([line["x_mm"], line["y_mm"]])
        except (CenterlineNotFound, ValueError):
            shape = None  # display only: a frame without a traceable centerline has no shape
    obs = TipObservation(tip=tip, stamp=frame.stamp, tissue=tissue, shape=shape, tissue_reason=tissue_reason)
    return FrameResult(frame, obs, None, tissue_reason, tissue_mm)


FrameProcessor = Callable[[FrameResult], None]
"""Called with each frame's vision result (on the worker thread in real time)."""


class FrameTracker:
    """``TipTracker`` on a camera: see the module docstring. ``processed`` counts frames run
    through the vision, ``lost`` those without a tip pose."""

    def __init__(self, source: FrameSource, config: FrameVisionConfig,
                 processors: Sequence[FrameProcessor] = (), threaded: bool = True) -> None:
        self.source = source
        self.config = config
        self.processors: list[FrameProcessor] = list(processors)
        self.threaded = bool(threaded)
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._result: FrameResult | None = None
        self._last_index: int | None = None
        self._error: str | None = None
        self.processed = 0
        self.lost = 0
        self._thread: threading.Thread | None = None
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="frame-path", daemon=True)
            self._thread.start()

    @property
    def last_result(self) -> FrameResult | None:
        """The newest frame's vision result (tissue loss reasons included)."""
        with self._lock:
            return self._result

    def latest(self) -> TipObservation | None:
        """Newest observation (None before the first frame or while a marker is lost); raises
        DeviceError when the camera is gone or the vision failed."""
        if self.threaded:
            self.source.latest()  # raises when the camera is gone or stale
            with self._lock:
                error, result = self._error, self._result
        else:
            frame = self.source.latest()
            if frame is not None and frame.index != self._last_index:
                self._process(frame)
            error, result = self._error, self._result
        if error is not None:
            raise DeviceError(f"frame path: {error}")
        return None if result is None else result.observation

    def close(self) -> None:
        self._closed.set()
        if self._thread is not None and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> "FrameTracker":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _process(self, frame: Frame) -> None:
        self._last_index = frame.index
        try:
            result = observe_frame(frame, self.config)
            for proc in self.processors:
                proc(result)
            error = None
        except Exception as exc:  # a vision bug must not pass silently
            result, error = None, f"vision failed: {exc!r}"
        with self._lock:
            self._error = error
            if result is not None:
                self._result = result
                self.processed += 1
                if result.observation is None:
                    self.lost += 1

    def _run(self) -> None:
        wait = getattr(self.source, "wait_frame", None)
        while not self._closed.is_set():
            if wait is not None:
                frame = wait(-1 if self._last_index is None else self._last_index, timeout=0.1)
            else:
                try:
                    frame = self.source.latest()
                except DeviceError:
                    frame = None  # latest() on the loop's side reports the loss
                if frame is None or frame.index == self._last_index:
                    self._closed.wait(POLL_S)
                    continue
            if frame is None or frame.index == self._last_index:
                continue
            self._process(frame)


__all__ = ["FrameTracker", "FrameVisionConfig", "FrameResult", "FrameProcessor", "observe_frame"]
