"""Real-time scheduling for the control thread, where the system allows it.

``make_realtime()`` puts the *calling thread* under ``SCHED_FIFO`` (a fixed priority above
every time-shared process, so CPU-bound neighbours cannot preempt it) and locks the process's
memory (``mlockall(MCL_CURRENT | MCL_FUTURE)`` through libc, so a page fault never stalls a
tick). Either may be refused — no ``CAP_SYS_NICE``/``CAP_IPC_LOCK``, an ``RLIMIT_RTPRIO`` of 0,
a container without the capability, a platform without the call — and the result says which
was granted and why not, so the caller can print a clear message and run on time-shared
scheduling instead.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import threading
from dataclasses import dataclass, field

MCL_CURRENT = 1
MCL_FUTURE = 2
DEFAULT_PRIORITY = 80
"""SCHED_FIFO priority of the control thread (1-99): above the kernel's threaded interrupt
handlers (50), so no interrupt thread delays a tick, and below the kernel's own per-CPU
threads (99). The loop sleeps most of each period, so the handlers still run."""


@dataclass(frozen=True)
class RealtimeStatus:
    """What ``make_realtime`` obtained."""

    sched_fifo: bool
    priority: int | None
    memory_locked: bool
    problems: tuple[str, ...] = field(default=())
    """One sentence per refusal, naming the call, the error and the usual remedy."""

    def to_dict(self) -> dict:
        return {"sched_fifo": self.sched_fifo, "priority": self.priority, "memory_locked": self.memory_locked,
                "problems": list(self.problems)}


def _why(exc: OSError, what: str, remedy: str) -> str:
    name = errno.errorcode.get(exc.errno or 0, str(exc.errno))
    return f"{what} refused ({name}: {exc.strerror}); {remedy}"


def make_realtime(priority: int = DEFAULT_PRIORITY, lock_memory: bool = True,
                  helpers: tuple[threading.Thread, ...] = ()) -> RealtimeStatus:
    """SCHED_FIFO at ``priority`` for the calling thread, and ``mlockall`` if ``lock_memory``.

    ``helpers``: running threads the control thread waits on for the GIL (``lock_holders()``):
    they get SCHED_FIFO one level below, because a time-shared thread preempted by a CPU-bound
    neighbour while it holds the GIL would stall the control thread for a whole time slice
    (priority inversion). The collector is frozen too (``gc.freeze``): objects made during
    set-up are never scanned again, so a collection on the control thread stays short."""
    if not (isinstance(priority, int) and 1 <= priority <= 99):
        raise ValueError(f"priority must be an integer 1-99, got {priority!r}")
    problems: list[str] = []
    fifo = False
    gc.collect()
    gc.freeze()
    if not hasattr(os, "sched_setscheduler"):
        problems.append("SCHED_FIFO is not available on this platform (no os.sched_setscheduler)")
    else:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            fifo = True
            for th in helpers:
                if th.native_id is not None and th.is_alive():
                    os.sched_setscheduler(th.native_id, os.SCHED_FIFO, os.sched_param(max(priority - 1, 1)))
        except OSError as exc:
            problems.append(_why(exc, f"sched_setscheduler(SCHED_FIFO, {priority})",
                                 "run as root, grant CAP_SYS_NICE, or raise RLIMIT_RTPRIO (ulimit -r)"))
    locked = False
    if lock_memory:
        path = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(path, use_errno=True) if path else None
        except OSError:
            libc = None
        if libc is None or not hasattr(libc, "mlockall"):
            problems.append("mlockall is not available (no libc with mlockall)")
        elif libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            problems.append(_why(OSError(err, os.strerror(err)), "mlockall(MCL_CURRENT | MCL_FUTURE)",
                                 "grant CAP_IPC_LOCK or raise RLIMIT_MEMLOCK (ulimit -l)"))
        else:
            locked = True
    return RealtimeStatus(sched_fifo=fifo, priority=priority if fifo else None, memory_locked=locked,
                          problems=tuple(problems))


def lock_holders() -> tuple[threading.Thread, ...]:
    """The other running Python threads of this process (driver threads, a frame worker thread,
    the stats thread): each may hold the interpreter lock the control thread needs, so each is
    a ``helpers`` entry for ``make_realtime``. They wait on I/O or timers most of the time."""
    me = threading.current_thread()
    foreign = getattr(threading, "_DummyThread", ())  # threads started outside Python (Zenoh's): left alone
    return tuple(t for t in threading.enumerate() if t is not me and t.is_alive() and not isinstance(t, foreign))


def current_policy() -> str:
    """The calling thread's scheduling policy by name (``SCHED_OTHER``, ``SCHED_FIFO``, ...)."""
    if not hasattr(os, "sched_getscheduler"):
        return "unknown"
    pol = os.sched_getscheduler(0)
    for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE"):
        if getattr(os, name, None) == pol:
            return name
    return str(pol)


__all__ = ["make_realtime", "RealtimeStatus", "current_policy", "lock_holders", "DEFAULT_PRIORITY"]
