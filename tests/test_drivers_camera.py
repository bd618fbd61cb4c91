"""Camera driver and tip tracker on real video through OpenCV: files written by
cv2.VideoWriter and an MJPEG-over-HTTP camera that goes away and comes back."""
from __future__ import annotations

import math
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

import slave.vision  # noqa: F401  (imported up front: the tracker's lazy import would eat the short clip)
from slave.devices import DeviceError, TipTracker
from slave.drivers.camera import Camera, CameraTipTracker, CaptureConfig

MM_PER_PX = 0.2
BASE_PX = (40.0, 200.0)
SIZE = (320, 240)  # width, height


def to_px(x_mm: float, y_mm: float) -> tuple[int, int]:
    return BASE_PX[0] + x_mm / MM_PER_PX, BASE_PX[1] - y_mm / MM_PER_PX  # image up = +y


def draw_catheter(angle_deg: float, markers: bool = True) -> tuple[np.ndarray, dict]:
    """A straight shaft of 30 mm, then a 15 mm rigid tip at ``angle_deg`` with two red
    markers 4 mm and 12 mm along it; returns the image and its truth (mm, deg)."""
    img = np.full((SIZE[1], SIZE[0], 3), 205, np.uint8)
    a = math.radians(angle_deg)
    knee = (30.0, 0.0)
    end = (knee[0] + 15.0 * math.cos(a), knee[1] + 15.0 * math.sin(a))
    prox = (knee[0] + 4.0 * math.cos(a), knee[1] + 4.0 * math.sin(a))
    dist = (knee[0] + 12.0 * math.cos(a), knee[1] + 12.0 * math.sin(a))
    shift = 4  # sub-pixel drawing precision
    pts = [to_px(0, 0), to_px(*knee), to_px(*end)]
    fixed = [(round(u * 2**shift), round(v * 2**shift)) for u, v in pts]
    cv2.line(img, fixed[0], fixed[1], (40, 40, 40), 12, cv2.LINE_AA, shift)
    cv2.line(img, fixed[1], fixed[2], (40, 40, 40), 12, cv2.LINE_AA, shift)
    discs = [(to_px(0, 0), (0, 200, 0), 7)]
    if markers:
        discs += [(to_px(*prox), (0, 0, 230), 4), (to_px(*dist), (0, 0, 230), 4)]
    for centre, colour, radius in discs:
        cv2.circle(img, (round(centre[0] * 2**shift), round(centre[1] * 2**shift)), radius * 2**shift,
                   colour, -1, cv2.LINE_AA, shift)
    return img, {"angle_deg": angle_deg, "distal_mm": dist, "end_mm": end}


def write_video(path, angles, fps=50.0, fourcc="FFV1", markers=True):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, SIZE)
    assert writer.isOpened()
    truths = []
    for angle in angles:
        img, truth = draw_catheter(angle, markers)
        writer.write(img)
        truths.append(truth)
    writer.release()
    return truths


def test_video_file_frames_are_stamped_newest_only_and_its_end_is_the_device_going_away(tmp_path):
    path = tmp_path / "bench.avi"
    write_video(path, [10.0 + i for i in range(15)], fps=50.0)
    with Camera(CaptureConfig(source=str(path), stale_after=0.1)) as camera:
        frames = []
        index = -1
        while True:
            frame = camera.wait_frame(index, timeout=0.5)
            if frame is None:
                break
            frames.append(frame)
            index = frame.index
        assert frame is None
        assert len(frames) == 15 and [f.index for f in frames] == list(range(15))
        assert all(b.stamp > a.stamp for a, b in zip(frames, frames[1:]))
        assert frames[0].image.shape == (SIZE[1], SIZE[0], 3)
        time.sleep(0.15)
        with pytest.raises(DeviceError, match="end of the video file"):
            camera.latest()


def test_slow_consumer_gets_the_newest_frame_and_older_ones_are_dropped(tmp_path):
    path = tmp_path / "fast.avi"
    write_video(path, [20.0] * 30, fps=200.0)
    with Camera(CaptureConfig(source=str(path), fps=200.0, stale_after=0.5)) as camera:
        first = camera.latest()
        time.sleep(0.06)  # ~12 frames arrive meanwhile
        newest = camera.latest()
        assert newest.index - first.index >= 3
        assert camera.dropped >= newest.index - first.index - 1


def test_tip_tracker_runs_track_markers_on_the_frames(tmp_path):
    path = tmp_path / "bend.avi"
    angles = [15.0 + 2.0 * i for i in range(24)]
    truths = write_video(path, angles, fps=30.0)
    by_angle = {t["angle_deg"]: t for t in truths}
    camera = Camera(CaptureConfig(source=str(path), stale_after=0.2))
    tracker = CameraTipTracker(camera, MM_PER_PX, BASE_PX, tip_offset=3.0e-3)
    try:
        assert isinstance(tracker, TipTracker)
        seen = {}
        deadline = time.monotonic() + 3.0
        while len(seen) < 4 and time.monotonic() < deadline:
            try:
                obs = tracker.latest()
            except DeviceError:
                break
            if obs is not None:
                seen[obs.stamp] = obs
            time.sleep(0.01)
        assert len(seen) >= 4
        for obs in seen.values():
            phi_deg = math.degrees(obs.tip[2])
            truth = min(by_angle.values(), key=lambda t: abs(t["angle_deg"] - phi_deg))
            assert phi_deg == pytest.approx(truth["angle_deg"], abs=1.0)
            # distal marker + 3 mm along the tip axis = 15 mm from the knee: the drawn tip end
            assert obs.tip[0] * 1e3 == pytest.approx(truth["end_mm"][0], abs=0.3)
            assert obs.tip[1] * 1e3 == pytest.approx(truth["end_mm"][1], abs=0.3)
        assert tracker.processed >= len(seen)
    finally:
        tracker.close()
        camera.close()


def test_tip_tracker_reports_no_pose_when_the_markers_are_lost(tmp_path):
    path = tmp_path / "occluded.avi"
    write_video(path, [30.0] * 20, fps=30.0, markers=False)
    with Camera(CaptureConfig(source=str(path), stale_after=0.2)) as camera, \
            CameraTipTracker(camera, MM_PER_PX, BASE_PX) as tracker:
        assert wait_until(lambda: tracker.processed >= 3)
        assert tracker.latest() is None and tracker.lost == tracker.processed


def wait_until(predicate, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_missing_sources_are_device_errors(tmp_path):
    with pytest.raises(DeviceError, match="no such video file"):
        Camera(CaptureConfig(source=str(tmp_path / "none.avi")))
    with pytest.raises(DeviceError, match="no frame"):
        Camera(CaptureConfig(source=63, open_timeout=0.3))  # /dev/video63: not there
    with pytest.raises(ValueError, match="source"):
        CaptureConfig(source="")


class _MjpegCamera:
    """A network camera: MJPEG over HTTP on loopback that can be switched off and on."""

    def __init__(self, port: int = 0) -> None:
        frame, _ = draw_catheter(30.0)
        jpeg = cv2.imencode(".jpg", frame)[1].tobytes()
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 (http.server API)
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                try:
                    while owner.running:
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                                         % len(jpeg) + jpeg + b"\r\n")
                        time.sleep(1 / 30)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def log_message(self, *args):
                pass

        self.running = True
        self.server = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        self.server.daemon_threads = True
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/stream.mjpg"

    def stop(self) -> None:
        self.running = False
        self.server.shutdown()
        self.server.server_close()


def test_network_camera_that_disappears_is_reported_and_reconnected():
    source = _MjpegCamera()
    camera = Camera(CaptureConfig(source=source.url, stale_after=0.2, reconnect_interval=0.1))
    try:
        assert camera.latest().image.shape == (SIZE[1], SIZE[0], 3)
        port = source.port
        source.stop()  # unplugged
        deadline, error = time.monotonic() + 3.0, None
        while time.monotonic() < deadline and error is None:
            try:
                camera.latest()
                time.sleep(0.02)
            except DeviceError as exc:
                error = str(exc)
        assert error is not None and "old" in error
        source = _MjpegCamera(port)  # plugged back in at the same address
        deadline, frame = time.monotonic() + 5.0, None
        while time.monotonic() < deadline and frame is None:
            try:
                frame = camera.latest()
            except DeviceError:
                time.sleep(0.05)
        assert frame is not None and camera.reconnects >= 1
    finally:
        camera.close()
        source.stop()
