"""One commanding master per catheter: the lease the slave grants and the master renews.

A master asks on ``master/lease`` (:data:`shared.contract.messages.LEASE_REQUEST`) with a random
holder id; the slave answers on ``slave/lease``. The slave grants the lease when it is free, has expired, or is already
that master's, for ``ttl`` s from the request; while it runs, anyone else is refused with the
holder's name. Every ``master/servo`` and ``master/command`` carries the holder id (``lease``) and
the endpoint acts only on the holder's (an e-stop is obeyed from anyone). The lease ends when its
holder gives it back, stops renewing for ``ttl`` s, or its liveliness token goes away.

The lease is not access control (a peer that can read ``master/servo`` sees the holder id):
it keeps two honest consoles from commanding one catheter at once. Who may command at all (and
so who may ask for the lease, a put on ``master/*``) is the job of TLS and the access-control
rules.

The same exchange carries the clock offset (NTP-style): each request holds the master's send
time ``t0`` and its current estimate of its clock minus the slave's (``offset``). The slave
moves stamps onto its own clock with it, after checking that the estimate does not make this
very request arrive before it was sent (:func:`offset_plausible`): an offset that made stale
targets look fresh would do exactly that.
"""
from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass

HOLDER_ID = re.compile(r"^[A-Za-z0-9_\-]{8,64}$")
DEFAULT_TTL_S = 1.0
"""Lease lifetime without renewal, s (the master renews every quarter of it)."""


@dataclass(frozen=True)
class LeaseReply:
    """The slave's answer to one request (``expires_in`` s on the slave's clock)."""

    granted: bool
    ttl: float
    holder_name: str | None
    expires_in: float | None
    reason: str | None = None
    changed: bool = False
    """A different master holds the lease than before this request (sequence numbers restart)."""


class Lease:
    """The lease state; thread-safe (Zenoh's query and sample callbacks run on several threads).
    ``now`` arguments are the slave's monotonic clock, s."""

    def __init__(self, ttl: float = DEFAULT_TTL_S) -> None:
        if not (math.isfinite(ttl) and ttl > 0):
            raise ValueError(f"ttl: must be > 0 s, got {ttl!r}")
        self.ttl = float(ttl)
        self._lock = threading.Lock()
        self._holder: str | None = None
        self._name: str | None = None
        self._expires = -math.inf

    def _live(self, now: float) -> bool:
        return self._holder is not None and now < self._expires

    def acquire(self, holder: str, name: str, now: float) -> LeaseReply:
        """Grant or renew the lease to ``holder`` (``name``: who it is, for refusals), or refuse."""
        if not HOLDER_ID.match(holder):
            return LeaseReply(False, self.ttl, None, None, "holder: 8-64 of [A-Za-z0-9_-] expected")
        with self._lock:
            if self._live(now) and self._holder != holder:
                return LeaseReply(False, self.ttl, self._name, self._expires - now,
                                  f"commanded by {self._name} (lease expires in {self._expires - now:.2f} s "
                                  "unless renewed)")
            changed = self._holder != holder
            self._holder, self._name, self._expires = holder, name or holder, now + self.ttl
            return LeaseReply(True, self.ttl, self._name, self.ttl, None, changed)

    def release(self, holder: str) -> bool:
        """The holder gives the lease back; False when ``holder`` did not hold it."""
        with self._lock:
            if self._holder != holder:
                return False
            self._holder, self._name, self._expires = None, None, -math.inf
            return True

    def drop(self) -> str | None:
        """End the lease whoever holds it (its master's liveliness went away); its name or None."""
        with self._lock:
            name = self._name if self._holder is not None else None
            self._holder, self._name, self._expires = None, None, -math.inf
            return name

    def check(self, holder: str | None, now: float) -> str | None:
        """Why a message from ``holder`` must not be acted upon, or None when it holds the lease."""
        with self._lock:
            if holder is None:
                return "lease: none held (acquire slave/lease first)"
            if self._holder != holder:
                return (f"lease: commanded by {self._name}" if self._live(now)
                        else "lease: not granted to this master")
            if not self._live(now):
                return f"lease: expired {now - self._expires:.3f} s ago"
            return None

    def holder_name(self, now: float) -> str | None:
        with self._lock:
            return self._name if self._live(now) else None


def offset_plausible(t0: float, offset: float, received: float, tolerance: float) -> bool:
    """Whether ``offset`` (s, the master's clock minus the slave's) is consistent with a request
    sent at ``t0`` (master's clock) and received at ``received`` (slave's clock): moved onto the
    slave's clock, the send time must not come after the receipt by more than ``tolerance`` s."""
    if not all(math.isfinite(v) for v in (t0, offset, received)):
        return False
    return received - (t0 - offset) >= -tolerance
