"""Pseudo-terminal plumbing for serial-device emulators.

A :class:`PtyPort` owns one pty pair: clients (pyserial, zaber-motion) open ``path``
(``/dev/pts/N``) as if it were a USB-serial adapter; the emulator reads and writes the
master side. A :class:`SerialEmulator` runs a protocol handler on a background thread.

``link`` optionally names a stable symlink to the current pty (like udev's
``/dev/serial/by-id/...``): :meth:`SerialEmulator.replug` closes the pty (the client sees
the device vanish) and re-creates it behind the same link, so reconnection can be tested
through the real kernel path. :meth:`SerialEmulator.mute` keeps the port open but stops
answering (a powered-down device on a live adapter).
"""
from __future__ import annotations

import os
import select
import sys
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Protocol


class PtyPort:
    """One raw-mode pty pair; the emulator side is the master fd."""

    def __init__(self, link: str | os.PathLike[str] | None = None) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline: bytes pass through untouched
        tty.setraw(self.master)
        self.path = os.ttyname(self._slave)
        self.link = Path(link) if link is not None else None
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.path)
            tmp.replace(self.link)
        self.closed = False

    def read(self, timeout: float) -> bytes:
        """Bytes the client wrote, waiting at most ``timeout`` s; b"" when none."""
        if self.closed:
            time.sleep(max(0.0, timeout))  # unplugged: nothing arrives (and no busy loop)
            return b""
        try:
            ready, _, _ = select.select([self.master], [], [], max(0.0, timeout))
        except (OSError, ValueError):  # closed under us by replug()/close()
            return b""
        if not ready:
            return b""
        try:
            return os.read(self.master, 4096)
        except OSError:  # EIO while no client holds the slave side open
            time.sleep(min(timeout, 0.01))
            return b""

    def write(self, data: bytes) -> None:
        if self.closed:
            return
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.master, view)
            except BlockingIOError:
                time.sleep(0.001)
                continue
            view = view[n:]

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class ProtocolHandler(Protocol):
    """What a :class:`SerialEmulator` drives: bytes in, replies out, time passes."""

    def feed(self, data: bytes, now: float) -> list[bytes]:
        """Consume received bytes; return the replies to send now."""
        ...

    def poll(self, now: float) -> list[bytes]:
        """Advance device time; return unsolicited replies (e.g. a move finished)."""
        ...


class SerialEmulator:
    """Serves a protocol handler on a pty from a daemon thread.

    ``baud`` paces the replies as the real line would (10 bit times per byte, 8N1), so
    a client that floods a 9600-baud device sees the same backlog it would on hardware.
    """

    def __init__(self, handler: ProtocolHandler, baud: int | None = None,
                 link: str | os.PathLike[str] | None = None,
                 clock: Callable[[], float] = time.monotonic, idle_poll_s: float = 0.005) -> None:
        self.handler = handler
        self.baud = baud
        self._link = link
        self._clock = clock
        self._idle_poll_s = idle_poll_s
        self._port = PtyPort(link)
        self._muted = threading.Event()
        self._stop = threading.Event()
        self._port_lock = threading.Lock()
        self.bytes_received = 0
        self._thread = threading.Thread(target=self._serve, name=f"emulator:{self._port.path}", daemon=True)
        self._thread.start()

    @property
    def path(self) -> str:
        """The client-side device path (``/dev/pts/N``)."""
        return self._port.path

    @property
    def link(self) -> str | None:
        return str(self._port.link) if self._port.link is not None else None

    def mute(self, muted: bool = True) -> None:
        """Stop (or resume) answering; received bytes are discarded while muted."""
        (self._muted.set if muted else self._muted.clear)()

    def replug(self, down_s: float = 0.0) -> None:
        """Unplug the device (close the pty), wait ``down_s``, plug it back in on a new pty
        behind the same link. Device state (position, settings) survives, like a USB
        adapter pulled and re-inserted while the controller keeps power."""
        self.unplug()
        time.sleep(down_s)
        self.plug()

    def unplug(self) -> None:
        """Close the pty (and remove the link): the client sees the device vanish."""
        with self._port_lock:
            if self._port.closed:
                return
            if self._port.link is not None:
                self._port.link.unlink(missing_ok=True)
            self._port.close()

    def plug(self) -> None:
        """After :meth:`unplug`: a new pty behind the same link (a no-op while plugged in)."""
        with self._port_lock:
            if self._port.closed:
                self._port = PtyPort(self._link)

    @property
    def plugged(self) -> bool:
        return not self._port.closed

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        with self._port_lock:
            if self._port.link is not None:
                self._port.link.unlink(missing_ok=True)
            self._port.close()

    def __enter__(self) -> "SerialEmulator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _send(self, port: PtyPort, replies: list[bytes]) -> None:
        for reply in replies:
            if self.baud:
                time.sleep(len(reply) * 10.0 / self.baud)
            port.write(reply)

    def _serve(self) -> None:
        while not self._stop.is_set():
            with self._port_lock:
                port = self._port
            data = port.read(self._idle_poll_s)
            now = self._clock()
            try:
                if data:
                    self.bytes_received += len(data)
                    if self._muted.is_set():
                        continue
                    replies = self.handler.feed(data, now)
                else:
                    replies = []
                replies += self.handler.poll(now)
            except Exception as exc:  # a handler bug must not kill the device thread
                print(f"emulator {port.path}: handler error: {exc!r}", file=sys.stderr)
                continue
            if replies and not self._muted.is_set():
                with self._port_lock:
                    if port is self._port:
                        self._send(port, replies)
