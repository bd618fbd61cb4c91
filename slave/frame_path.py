"""The slave's camera path: frames in, tip and tissue observations out, off the control loop.

A :class:`FrameTracker` reads a camera (:class:`shared.devices.FrameSource`: the OpenCV
driver, or the simulated bench's rendered camera), runs the slave's vision on every new frame
(:func:`observe_frame`: the tip markers, the tissue's blue disc, optionally the centerline) and
offers the newest result as a :class:`shared.devices.TipObservation` (``TipTracker``
interface). In real time (``threaded=True``) the vision runs in a worker the control loop never
waits on (:class:`slave.worker.LatestWorker`: a thread, or a process that opens the camera
itself): ``latest()`` only takes the newest result, and the observation's ``stamp`` (exposure
time) gives its age. In simulated time (scenarios run faster than real time,
``threaded=False``) each delivered frame is processed when the loop first asks for it — what a
worker that keeps up would give, without wall-clock threads in a simulation.

Per-frame processors (``processors``) are called in the worker with each frame's
:class:`FrameResult` after the vision, e.g. a shape-based force estimator; an exception in one
is a vision failure (the tracker raises DeviceError, the slave goes to safe hold).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from shared.devices import DeviceError, Frame, FrameSource, TipObservation
from slave.worker import LatestWorker, NextItem, WorkerLost, WorkResult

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
"""Called with each frame's vision result (in the worker in real time)."""


def next_frames(source: FrameSource) -> NextItem:
    """``next_item(timeout)`` over a camera: its next new frame (None when none came within
    ``timeout`` s); raises DeviceError when the camera is gone or stale."""
    last = {"index": None}

    def next_item(timeout: float) -> Frame | None:
        wait = getattr(source, "wait_frame", None)
        frame = wait(-1 if last["index"] is None else last["index"], timeout=timeout) if wait is not None else None
        if frame is None:
            latest = source.latest()  # raises when the camera is gone or stale
            if wait is None and (latest is None or latest.index == last["index"]):
                time.sleep(min(POLL_S, timeout))
                return None
            frame = latest
        if frame is None or frame.index == last["index"]:
            return None
        last["index"] = frame.index
        return frame
    return next_item


class FrameTracker:
    """``TipTracker`` on a camera: see the module docstring. ``processed`` counts frames run
    through the vision, ``lost`` those without a tip pose.

    ``backend`` (real time only): ``"thread"`` runs the vision on a thread of this process,
    ``"process"`` in a worker process (:class:`slave.worker.LatestWorker`) that opens the
    camera itself with ``open_source()`` (``source`` is then None): the frames are decoded and
    measured there and only the small results cross to this process, so the vision never
    holds this interpreter's lock. The worker's loss is a DeviceError, as the camera's is."""

    def __init__(self, source: FrameSource | None, config: FrameVisionConfig,
                 processors: Sequence[FrameProcessor] = (), threaded: bool = True, *,
                 backend: str = "thread", open_source: Callable[[], FrameSource] | None = None) -> None:
        if backend == "process" and (open_source is None or not threaded):
            raise ValueError("FrameTracker: the process back end needs open_source and threaded=True")
        if backend != "process" and source is None:
            raise ValueError("FrameTracker: a source is needed (or backend='process' with open_source)")
        self.source = source
        self.config = config
        self.processors: list[FrameProcessor] = list(processors)
        self.threaded = bool(threaded)
        self.backend = backend
        self._result: FrameResult | None = None
        self._last_index: int | None = None
        self._error: str | None = None
        self._seen = 0
        self._lost_worker: str | None = None
        self.processed = 0
        """Frames run through the vision (with the process back end: as of the newest result)."""
        self.lost = 0
        """Of those, frames without a tip pose."""
        self._worker: LatestWorker | None = None
        if self.threaded:
            if backend == "process":
                assert open_source is not None
                self._worker = LatestWorker(self._observe_remote, "frame-path", backend="process",
                                            source=lambda: next_frames(open_source()))
            else:
                self._worker = LatestWorker(self._observe, "frame-path", source=lambda: next_frames(source))

    @property
    def last_result(self) -> FrameResult | None:
        """The newest frame's vision result (tissue loss reasons included; with the process
        back end its ``frame`` carries no pixels)."""
        return self._result

    @property
    def worker(self) -> LatestWorker | None:
        """The worker (None in simulated time)."""
        return self._worker

    def latest(self) -> TipObservation | None:
        """Newest observation (None before the first frame or while a marker is lost); raises
        DeviceError when the camera is gone, the vision failed or its worker is lost."""
        if self._worker is not None:
            if self.source is not None:
                self.source.latest()  # raises when the camera is gone or stale
            try:
                self._take(self._worker.latest())
            except WorkerLost as exc:
                self._lost_worker = str(exc)
                raise DeviceError(f"frame path: {exc}") from None
            if self._lost_worker is not None:  # a new worker, but no frame from it yet
                raise DeviceError(f"frame path: {self._lost_worker}; restarted, no frame from it yet")
        else:
            frame = self.source.latest()
            if frame is not None and frame.index != self._last_index:
                self._last_index = frame.index
                self._take_value(*_observe_or_error(self._observe, frame))
        if self._error is not None:
            raise DeviceError(f"frame path: {self._error}")
        return None if self._result is None else self._result.observation

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close(timeout=2.0)

    def __enter__(self) -> "FrameTracker":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _observe(self, frame: Frame) -> FrameResult:
        """The vision, then every processor, on one frame (in the worker in real time)."""
        result = observe_frame(frame, self.config)
        for proc in self.processors:
            proc(result)
        self.processed += 1
        if result.observation is None:
            self.lost += 1
        return result

    def _observe_remote(self, frame: Frame) -> tuple[FrameResult, int, int]:
        """``_observe`` in the worker process: the result without the pixels (they stay there),
        with the worker's counts."""
        result = self._observe(frame)
        bare = Frame(image=np.empty((0, 0, 3), np.uint8), stamp=frame.stamp, index=frame.index)
        return replace(result, frame=bare), self.processed, self.lost

    def _take(self, res: WorkResult | None) -> None:
        if res is None or res.count == self._seen:
            return
        self._seen = res.count
        self._lost_worker = None
        if res.error is not None and isinstance(res.error, DeviceError):
            self._take_value(None, str(res.error))  # the camera, seen from the worker
        elif res.error is not None:
            self._take_value(None, f"vision failed: {res.error!r}")
        elif self.backend == "process":
            result, self.processed, self.lost = res.value
            self._take_value(result, None)
        else:
            self._take_value(res.value, None)

    def _take_value(self, result: FrameResult | None, error: str | None) -> None:
        self._error = error
        if result is not None:
            self._result = result


def _observe_or_error(fn: Callable[[Frame], FrameResult], frame: Frame) -> tuple[FrameResult | None, str | None]:
    try:
        return fn(frame), None
    except Exception as exc:  # a vision bug must not pass silently
        return None, f"vision failed: {exc!r}"


__all__ = ["FrameTracker", "FrameVisionConfig", "FrameResult", "FrameProcessor", "observe_frame", "next_frames"]
