"""Frame work off the control thread: the newest item in, the newest result out.

``LatestWorker(fn)`` runs ``fn(item)`` off the control loop and keeps the newest result. The
loop only ever calls ``submit`` and ``latest``, which never wait for ``fn``: an item not yet
started is replaced by a newer one (the loop never queues frames behind a slow estimate), and
``latest`` hands over the newest finished result, or None. An exception in ``fn`` is kept as
the result's ``error`` (the loop decides what it means) and the worker goes on with the next
item. With ``source`` the worker pulls its items itself instead (a camera's frames):
``source()`` is called once in the worker and returns ``next_item(timeout)``, which blocks up
to ``timeout`` s and returns an item, or None (nothing new).

Two back ends, one contract:

- ``backend="thread"``: a daemon thread in this process. Cheap, and ``fn`` sees the caller's
  objects as they change; but it shares the interpreter lock with the control thread, so its
  Python work delays the loop's ticks.
- ``backend="process"``: a forked child process. The child starts with a copy of the caller's
  objects as they are at the fork (``fn``'s state, ``source``'s factory: a camera opened in
  the child decodes its frames there) and keeps its own copy from then on; items and results
  cross one pipe as small pickled messages, one item in flight at a time (so a send never
  blocks on a full pipe: newer items wait in this process, replacing each other). The child
  holds no lock the loop needs. ``prepare(item)`` is called in this process just before an
  item is sent (to attach what the child's copy must learn first, e.g. the samples the loop
  recorded since the last item), and ``on_start()`` in this process right after each fork
  (what the loop recorded before it, the new child already has).

A worker that dies (the child exits or is killed, or an item stays unanswered for
``answer_timeout`` s, after which the child is killed) makes ``latest``/``submit`` raise
:class:`WorkerLost` until a new child has been started; that happens on its own
``restart_after`` s later, from the state of the caller's objects then (the loop-side copy).
``alive`` says whether a worker is running now.
"""
from __future__ import annotations

import multiprocessing
import os
import pickle
import select
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from shared.devices import DeviceError

BACKENDS = ("thread", "process")
ANSWER_TIMEOUT_S = 2.0
"""An item unanswered this long means the worker hangs (s): well over any frame's work."""
RESTART_AFTER_S = 0.5
"""Wait between a worker's loss and starting a new one (s)."""
CHILD_POLL_S = 0.001
"""A worker process looks for a new item this often (s): a small share of a frame period."""

NextItem = Callable[[float], Any]
"""``next_item(timeout)`` of a pulling worker: an item, or None when nothing new came."""


class WorkerLost(DeviceError):
    """The worker is gone (died, killed, hung): no results until it is back."""


@dataclass(frozen=True)
class WorkResult:
    """``fn``'s value for one item (or the exception it raised), with a running count."""

    item: Any
    """The item (None for a pulling process worker: its items stay in the child)."""
    value: Any
    error: BaseException | None
    count: int
    """Results produced so far, this one included (by this worker and those before it)."""


class LatestWorker:
    """See the module docstring. ``name`` names the thread or process."""

    def __init__(self, fn: Callable[[Any], Any], name: str = "frame-worker", *, backend: str = "thread",
                 source: Callable[[], NextItem] | None = None, prepare: Callable[[Any], Any] | None = None,
                 on_start: Callable[[], None] | None = None,
                 answer_timeout: float = ANSWER_TIMEOUT_S, restart_after: float = RESTART_AFTER_S) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
        self.name = name
        self.backend = backend
        self.dropped = 0
        """Items replaced before the worker started them."""
        self.restarts = 0
        """Workers started after a loss."""
        self._on_start = on_start
        impl = _ProcessWorker if backend == "process" else _ThreadWorker
        self._impl = impl(fn, name, source, prepare, answer_timeout, restart_after, self)

    def submit(self, item: Any) -> None:
        """Hand over the newest item (replacing one not yet started); raises WorkerLost while
        the worker is gone."""
        self._impl.submit(item)

    def latest(self) -> WorkResult | None:
        """The newest finished result (None before the first); raises WorkerLost while the
        worker is gone."""
        return self._impl.latest()

    @property
    def alive(self) -> bool:
        return self._impl.alive()

    @property
    def thread(self) -> threading.Thread | None:
        """The worker thread (thread back end; None for a process)."""
        return getattr(self._impl, "thread", None)

    @property
    def pid(self) -> int | None:
        """The worker process's id (process back end; None for a thread or while it is gone)."""
        return self._impl.pid() if self.backend == "process" else None

    def busy(self) -> bool:
        """An item is waiting or being worked on."""
        return self._impl.busy()

    def close(self, timeout: float = 1.0) -> None:
        self._impl.close(timeout)


class _ThreadWorker:
    def __init__(self, fn, name, source, prepare, answer_timeout, restart_after, owner: LatestWorker) -> None:
        self._fn, self._owner, self._source = fn, owner, source
        self._cond = threading.Condition()
        self._pending: Any = None
        self._has_pending = False
        self._working = False
        self._result: WorkResult | None = None
        self._count = 0
        self._closed = False
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def submit(self, item: Any) -> None:
        with self._cond:
            if self._has_pending:
                self._owner.dropped += 1
            self._pending, self._has_pending = item, True
            self._cond.notify()

    def latest(self) -> WorkResult | None:
        with self._cond:
            return self._result

    def alive(self) -> bool:
        return self.thread.is_alive()

    def busy(self) -> bool:
        with self._cond:
            return self._has_pending or self._working

    def close(self, timeout: float) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        if threading.current_thread() is not self.thread:
            self.thread.join(timeout)

    def _next(self) -> tuple[bool, Any]:
        with self._cond:
            while not self._has_pending and not self._closed:
                self._cond.wait()
            if self._closed:
                return False, None
            item, self._pending, self._has_pending = self._pending, None, False
            self._working = True
            return True, item

    def _run(self) -> None:
        next_item = self._source() if self._source is not None else None
        while True:
            if next_item is None:
                ok, item = self._next()
                if not ok:
                    return
            else:
                with self._cond:
                    if self._closed:
                        return
                item, error = _pull(next_item)
                if item is None and error is None:
                    continue
            value, error = _call(self._fn, item) if item is not None else (None, error)
            with self._cond:
                self._count += 1
                self._result = WorkResult(item, value, error, self._count)
                self._working = False


PULL_TIMEOUT_S = 0.1
"""A pulling worker waits this long for an item before it looks whether it should stop (s)."""


def _pull(next_item: NextItem) -> tuple[Any, BaseException | None]:
    """(item, None), (None, None) when nothing new came, or (None, the source's error) after a
    pause of ``PULL_TIMEOUT_S`` (a lost camera is reported at that rate, not in a busy loop)."""
    try:
        return next_item(PULL_TIMEOUT_S), None
    except Exception as exc:
        time.sleep(PULL_TIMEOUT_S)
        return None, exc


def _call(fn: Callable[[Any], Any], item: Any) -> tuple[Any, BaseException | None]:
    try:
        return fn(item), None
    except Exception as exc:
        return None, exc


class _ProcessWorker:
    """The process back end: see the module docstring. All of it runs on the caller's thread
    (no helper thread in this process): ``submit`` and ``latest`` send and drain the pipe."""

    def __init__(self, fn, name, source, prepare, answer_timeout, restart_after, owner: LatestWorker) -> None:
        self._fn, self._name, self._source, self._prepare = fn, name, source, prepare
        self._answer_timeout, self._restart_after = float(answer_timeout), float(restart_after)
        self._owner = owner
        self._ctx = multiprocessing.get_context("fork")
        self._proc: multiprocessing.process.BaseProcess | None = None
        self._conn: Any = None
        self._in_flight: Any = None
        self._sent_at: float | None = None
        self._pending: Any = None
        self._has_pending = False
        self._result: WorkResult | None = None
        self._count = 0
        self._lost: str | None = None
        self._lost_at = 0.0
        self._closed = False
        self._start()

    # -- the loop's side ------------------------------------------------------------------
    def submit(self, item: Any) -> None:
        self._check()
        if self._source is not None:
            raise TypeError("submit: this worker pulls its items from its source")
        if self._has_pending:
            self._owner.dropped += 1
        self._pending, self._has_pending = item, True
        self._pump()

    def latest(self) -> WorkResult | None:
        self._check()
        self._pump()
        return self._result

    def alive(self) -> bool:
        return self._lost is None and self._proc is not None and self._proc.is_alive()

    def pid(self) -> int | None:
        return self._proc.pid if self._lost is None and self._proc is not None else None

    def busy(self) -> bool:
        return self._has_pending or self._sent_at is not None

    def close(self, timeout: float) -> None:
        self._closed = True
        self._stop(timeout)

    # -- internals -------------------------------------------------------------------------
    def _start(self) -> None:
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=_child_main, name=self._name, daemon=True,
                                 args=(child, parent, self._fn, self._source))
        proc.start()
        if self._owner._on_start is not None:
            self._owner._on_start()
        child.close()  # the child holds the only other end: its death is EOF here
        self._proc, self._conn = proc, parent
        # one poll object, registered once: Connection.poll builds a selector per call
        self._poll = select.poll()
        self._poll.register(parent.fileno(), select.POLLIN)
        self._in_flight, self._sent_at = None, None

    def _stop(self, timeout: float, polite: bool = True) -> None:
        """End the child: ask it (``polite``, waiting up to ``timeout`` s), then kill it."""
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        if conn is not None:
            if polite:
                try:
                    conn.send_bytes(pickle.dumps(()))  # stop (closing the pipe alone also ends the child)
                except (OSError, ValueError):
                    pass
            conn.close()
        if proc is not None:
            if polite:
                proc.join(timeout)
            if proc.is_alive():
                proc.kill()
            proc.join(timeout)

    def _lose(self, reason: str) -> None:
        proc = self._proc
        self._stop(0.2, polite=False)  # on the loop's thread: no waiting for a hung child
        exitcode = proc.exitcode if proc is not None else None
        last = self._result.error if self._result is not None else None
        self._lost = (reason + (f" (exit code {exitcode})" if exitcode is not None else "")
                      + (f"; its last error: {last}" if last is not None else ""))
        self._lost_at = time.monotonic()
        self._sent_at = None

    def _check(self) -> None:
        """Raise WorkerLost while the worker is gone; start a new one when it is time."""
        if self._closed:
            raise WorkerLost(f"{self._name}: closed")
        if self._lost is None:
            return
        if time.monotonic() - self._lost_at < self._restart_after:
            raise WorkerLost(f"{self._name}: {self._lost}")
        self._lost = None
        self._owner.restarts += 1
        self._start()

    def _pump(self) -> None:
        """Take every answer waiting in the pipe, then send the pending item if none is in flight."""
        conn = self._conn
        try:
            while self._poll.poll(0):
                value, error = pickle.loads(conn.recv_bytes())
                self._count += 1
                item = self._in_flight if self._source is None else None
                self._result = WorkResult(item, value, error, self._count)
                self._in_flight, self._sent_at = None, None
        except (EOFError, OSError):
            self._lose("the worker process died")
            raise WorkerLost(f"{self._name}: {self._lost}") from None
        if self._source is None:
            if self._sent_at is not None and time.monotonic() - self._sent_at > self._answer_timeout:
                self._lose(f"no answer for {self._answer_timeout:.1f} s: killed")
                raise WorkerLost(f"{self._name}: {self._lost}")
            if self._sent_at is None and self._has_pending:
                item, self._pending, self._has_pending = self._pending, None, False
                msg = self._prepare(item) if self._prepare is not None else item
                try:
                    conn.send_bytes(pickle.dumps((msg,), pickle.HIGHEST_PROTOCOL))  # () means stop
                except (OSError, ValueError):
                    self._lose("the worker process died")
                    raise WorkerLost(f"{self._name}: {self._lost}") from None
                self._in_flight, self._sent_at = item, time.monotonic()


def _child_main(conn: Any, parent_end: Any, fn: Callable[[Any], Any], source: Callable[[], NextItem] | None) -> None:
    """The worker process: items in, results out, until the pipe closes or says stop, or the
    process that started it is gone (another worker may hold a copy of this pipe's other end,
    so the end of the pipe alone does not say it)."""
    parent_end.close()
    parent = os.getppid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent decides when the worker stops
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(os, "sched_setscheduler"):
        # time-shared, never the SCHED_FIFO of a control thread that forked it; and batch: a
        # woken worker does not preempt the loop on its CPU (it gets its share all the same)
        for policy in ("SCHED_BATCH", "SCHED_OTHER"):
            try:
                os.sched_setscheduler(0, getattr(os, policy), os.sched_param(0))
                break
            except (AttributeError, OSError):
                continue
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        cv2.setNumThreads(0)  # a forked child has none of the parent's OpenCV pool threads
    try:
        if source is None:
            while True:
                # sleep-and-look, not a blocking read: the loop's send then wakes no process
                # (a wake-up is a cross-CPU interrupt, costly on a virtual machine)
                if not conn.poll(0):
                    if os.getppid() != parent:
                        return
                    time.sleep(CHILD_POLL_S)
                    continue
                msg = pickle.loads(conn.recv_bytes())
                if not msg:  # stop
                    return
                _answer(conn, *_call(fn, msg[0]))
        else:
            try:
                next_item = source()
            except Exception as exc:  # e.g. the camera does not open: say why, then end
                _answer(conn, None, exc)
                return
            while not conn.poll(0) and os.getppid() == parent:
                item, error = _pull(next_item)
                if item is not None:
                    _answer(conn, *_call(fn, item))
                elif error is not None:
                    _answer(conn, None, error)
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        return


def _answer(conn: Any, value: Any, error: BaseException | None) -> None:
    """Send (value, error) to the loop; an exception that does not pickle goes as a
    RuntimeError with its text."""
    try:
        data = pickle.dumps((value, error), pickle.HIGHEST_PROTOCOL)
    except Exception:
        if error is None:
            raise
        data = pickle.dumps((value, RuntimeError(repr(error))), pickle.HIGHEST_PROTOCOL)
    conn.send_bytes(data)


__all__ = ["LatestWorker", "WorkResult", "WorkerLost", "BACKENDS", "NextItem"]
