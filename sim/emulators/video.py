"""The bench camera as a video stream on loopback: MJPEG over HTTP, as IP cameras serve it.

:class:`MjpegStream` renders a frame every ``1/fps`` s on its own thread (``render()`` returns a
BGR image, e.g. the simulated bench's current camera frame), encodes it as JPEG and serves the
newest one to every client of ``http://HOST:PORT/stream.mjpg`` as ``multipart/x-mixed-replace``
(what OpenCV's ``cv2.VideoCapture(url)`` reads through FFmpeg). A client that falls behind gets
the newest frame, never a backlog; with no client connected nothing is rendered. ``pause()`` stops the stream (clients see no new frames, as
when a camera stalls; new connections are refused) and ``resume()`` restarts it.

``latency_s`` is the camera's exposure-to-output delay (sensor readout, on-board compression,
its network stack): a frame is served that long after its exposure, never earlier, so the
stream's latency is the configured one and not whatever this process' rendering took. The
exposure is the moment ``render()`` was called, or the time it returns beside the image
(``(image, t)`` on ``time.monotonic``) when it knows when it sampled the scene: a busy process
can start the call milliseconds after the stream asked for it. A client that knows it (a datasheet figure, or
measured once) stamps frames with their exposure time as arrival − latency.
"""
from __future__ import annotations

import math
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

BOUNDARY = "catheterframe"
PATH = "/stream.mjpg"
JPEG_QUALITY = 95
"""High enough that the 4:2:0 chroma of the small saturated discs keeps their centroids."""


class MjpegStream:
    """MJPEG-over-HTTP server; see the module docstring."""

    def __init__(self, render: Callable[[], np.ndarray | tuple[np.ndarray, float]], fps: float = 30.0,
                 host: str = "127.0.0.1",
                 port: int = 0, latency_s: float = 0.0) -> None:
        if not (math.isfinite(fps) and 0 < fps <= 240):
            raise ValueError(f"fps must be in (0, 240], got {fps!r}")
        if not (math.isfinite(latency_s) and 0 <= latency_s <= 1.0):
            raise ValueError(f"latency_s must be in [0, 1] s, got {latency_s!r}")
        self.render = render
        self.fps = float(fps)
        self.latency_s = float(latency_s)
        self._pending: deque[tuple[float, bytes]] = deque()  # (release time, jpeg), oldest first
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._index = 0
        self._paused = threading.Event()
        self._closed = threading.Event()
        self.frames = 0
        self.errors = 0
        self._clients = 0
        stream = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                if self.path.split("?")[0] != PATH:
                    self.send_error(404)
                    return
                if stream._paused.is_set() or stream._closed.is_set():
                    self.send_error(503, "camera stopped")
                    return
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                stream._serve(self.wfile)

            def log_message(self, *args) -> None:
                pass

        self._server = ThreadingHTTPServer((host, port), Handler)
        self._server.daemon_threads = True
        self.url = f"http://{host}:{self._server.server_address[1]}{PATH}"
        self._threads = [threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                                          name="mjpeg-http", daemon=True),
                         threading.Thread(target=self._produce, name="mjpeg-render", daemon=True)]
        for t in self._threads:
            t.start()

    def pause(self) -> None:
        """Stop the stream: no new frames; open connections are dropped."""
        self._paused.set()
        with self._cond:
            self._cond.notify_all()

    def resume(self) -> None:
        self._paused.clear()

    @property
    def paused(self) -> bool:
        return self._paused.is_set()

    def close(self) -> None:
        self._closed.set()
        with self._cond:
            self._cond.notify_all()
        self._server.shutdown()
        self._server.server_close()
        for t in self._threads:
            t.join(timeout=2.0)

    def _produce(self) -> None:
        period = 1.0 / self.fps
        next_t = time.monotonic()
        while not self._closed.is_set():
            wake = min(next_t, self._pending[0][0]) if self._pending else next_t
            delay = wake - time.monotonic()
            if delay > 0:
                self._closed.wait(delay)
            self._release_due()
            if time.monotonic() < next_t:
                continue
            next_t = max(next_t + period, time.monotonic() - period)
            with self._cond:
                idle = self._clients == 0
            if self._paused.is_set() or idle:
                self._pending.clear()
                continue
            called = time.monotonic()
            try:
                out = self.render()
                image, exposed = out if isinstance(out, tuple) else (out, called)
                exposed = float(exposed)
                if not math.isfinite(exposed):
                    raise ValueError(f"render: exposure time {exposed!r} is not finite")
                exposed = max(exposed, called)  # a scene is not sampled before it is asked for
                ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            except Exception:  # a broken frame source must not kill the stream thread
                self.errors += 1
                continue
            if not ok:
                self.errors += 1
                continue
            self._pending.append((exposed + self.latency_s, buf.tobytes()))
            self._release_due()

    def _release_due(self) -> None:
        """Serve the pending frames whose release time has come (the newest of them to clients)."""
        now = time.monotonic()
        while self._pending and self._pending[0][0] <= now:
            _, jpeg = self._pending.popleft()
            with self._cond:
                self._jpeg, self._index = jpeg, self._index + 1
                self.frames += 1
                self._cond.notify_all()

    def _serve(self, out) -> None:
        with self._cond:
            self._clients += 1
            sent = self._index
        try:
            self._stream_to(out, sent)
        finally:
            with self._cond:
                self._clients -= 1

    def _stream_to(self, out, sent: int) -> None:
        while not self._closed.is_set() and not self._paused.is_set():
            with self._cond:
                while self._index == sent and not self._closed.is_set() and not self._paused.is_set():
                    self._cond.wait(0.5)
                if self._closed.is_set() or self._paused.is_set():
                    return
                jpeg, sent = self._jpeg, self._index
            try:
                out.write(f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n"
                          .encode("ascii") + jpeg + b"\r\n")
                out.flush()
            except (BrokenPipeError, ConnectionResetError, socket.timeout, OSError):
                return


__all__ = ["MjpegStream", "PATH", "BOUNDARY"]
