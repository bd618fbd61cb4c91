"""Frame work off the control thread: the newest item in, the newest result out.

``LatestWorker(fn)`` runs ``fn(item)`` on a daemon thread for the most recent ``submit``-ted
item (an item not yet started is replaced by a newer one: the control loop never queues
frames behind a slow estimate) and keeps the newest result. The loop only ever calls
``submit`` and ``latest``, which take a lock for a few attribute swaps and never wait for
``fn``. An exception in ``fn`` is kept as the result's ``error`` (the loop decides what it
means) and the thread goes on with the next item.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class WorkResult:
    """``fn``'s value for one item (or the exception it raised), with a running count."""

    item: Any
    value: Any
    error: BaseException | None
    count: int
    """Results produced so far, this one included."""


class LatestWorker:
    """See the module docstring. ``name`` names the thread."""

    def __init__(self, fn: Callable[[Any], Any], name: str = "frame-worker") -> None:
        self._fn = fn
        self._cond = threading.Condition()
        self._pending: Any = None
        self._has_pending = False
        self._result: WorkResult | None = None
        self._count = 0
        self.dropped = 0
        """Items replaced before the worker started them."""
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, item: Any) -> None:
        with self._cond:
            if self._has_pending:
                self.dropped += 1
            self._pending, self._has_pending = item, True
            self._cond.notify()

    def latest(self) -> WorkResult | None:
        with self._cond:
            return self._result

    @property
    def thread(self) -> threading.Thread:
        return self._thread

    def busy(self) -> bool:
        """An item is waiting or being worked on."""
        with self._cond:
            return self._has_pending or self._working

    def close(self, timeout: float = 1.0) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout)

    _working = False

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._has_pending and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                item, self._pending, self._has_pending = self._pending, None, False
                self._working = True
            try:
                value, error = self._fn(item), None
            except Exception as exc:
                value, error = None, exc
            with self._cond:
                self._count += 1
                self._result = WorkResult(item, value, error, self._count)
                self._working = False


__all__ = ["LatestWorker", "WorkResult"]
