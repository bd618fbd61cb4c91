"""What the master lets in from ``slave/*``: only the followed slave's messages, valid and in order.

The slave session that holds the catheter's session token (``alive/slave/<zid>``, declared
next to the contract's ``alive/slave``) is the one the master follows. Every ``slave/*`` sample
is checked, in this order:

1. attribution: the sample's Zenoh source info names the publishing session; a sample
   without it (``unattributed``), before any slave is followed (``no_slave``), or from another
   session (``foreign_publisher``) is dropped;
2. the message: size, JSON, schema, version (:func:`shared.contract.messages.decode`; its
   reasons: ``malformed``, ``schema``, ``non_finite`` …) and a known channel (``unknown_channel``);
3. order: ``seq`` strictly increasing per publisher and channel (``out_of_order``).

Every drop is counted per channel and reason (:attr:`InboundGuard.rejected`, the summary's
``inbound_rejected``) and handed on as an event. The source info is what the publisher
asserts, not a proof of identity: a peer that forges the slave's session id passes step 1.
Access control (only the slave's certificate or user may publish on ``slave/*``) is what keeps
such a peer out; this check catches a second publisher that does not forge (a stray viewer, a
second simulator, a stale slave), and a forger still shows: its sequence numbers interleave
with the slave's, and the slave's own messages then fail step 3. A burst of invalid
``slave/feedback`` from the followed session (``burst_count`` within ``burst_window`` s), or a
single one out of order (one publisher's ordered stream never goes back: that is a second
writer under its id), marks the feedback *suspect* for ``hold`` s: the console renders it as
stale (zero force) and warns, rather than trusting the next value that passes.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from shared.contract.keys import CHANNEL_MESSAGE
from shared.contract.messages import Rejected, decode


class _Early(Exception):
    """Internal: dropped before any slave was followed, counted once the followed one is known."""


class InboundGuard:
    """Thread-safe (Zenoh calls from its own threads). ``clock``: monotonic, s."""

    def __init__(self, clock: Callable[[], float] = time.monotonic, burst_count: int = 3,
                 burst_window: float = 0.5, hold: float = 0.5) -> None:
        if burst_count < 1 or not burst_window > 0 or not hold >= 0:
            raise ValueError(f"burst: need count >= 1, window > 0 s, hold >= 0 s; got {burst_count}, "
                             f"{burst_window}, {hold}")
        self.clock = clock
        self.burst_count, self.burst_window, self.hold = burst_count, burst_window, hold
        self._lock = threading.Lock()
        self._alive: dict[str, None] = {}  # slave session ids holding a token, in order of appearance
        self._last_seq: dict[tuple[str, str], int] = {}
        self._rejected: dict[str, dict[str, int]] = {}
        self._pending: dict[tuple[str, str], int] = {}
        self._early: dict[str, dict[tuple[str, str], int]] = {}
        """Per session: what it sent before any slave was followed. A slave's first messages
        may overtake its token; once its token comes they are forgiven, else they count."""
        self._bad_feedback: deque[float] = deque()
        self._suspect_until = -1e18
        self.accepted = 0
        self.sessions_seen: list[str] = []
        """Every slave session id that declared the token, in order (more than one: a second
        session claims the catheter, or the slave restarted)."""

    # ------------------------------------------------------------------ who is followed
    @property
    def followed(self) -> str | None:
        with self._lock:
            return next(iter(self._alive), None)

    def token(self, zid: str, alive: bool) -> None:
        """A slave session token appeared (``alive``) or went away."""
        with self._lock:
            if alive:
                if zid not in self._alive:
                    self._alive[zid] = None
                    self.sessions_seen.append(zid)
                if next(iter(self._alive)) == zid:
                    self._early.pop(zid, None)
            else:
                self._alive.pop(zid, None)
                for k in [k for k in self._last_seq if k[0] == zid]:
                    del self._last_seq[k]

    # ------------------------------------------------------------------ checks
    def check(self, channel: str, source_zid: str | None, payload: bytes) -> dict:
        """The decoded message, or :class:`Rejected` (already counted)."""
        try:
            with self._lock:
                followed = next(iter(self._alive), None)
            if source_zid is None:
                raise Rejected("unattributed", "no source info")
            if followed is None:
                with self._lock:
                    early = self._early.setdefault(source_zid[:32], {}) if len(self._early) < 64 else None
                    if early is not None:
                        early[(channel[:64], "no_slave")] = early.get((channel[:64], "no_slave"), 0) + 1
                if early is not None:
                    raise _Early()
                raise Rejected("no_slave", "no slave session token")
            if source_zid != followed:
                raise Rejected("foreign_publisher", f"session {source_zid[:8]}, following {followed[:8]}")
            name = CHANNEL_MESSAGE.get(channel)
            if name is None or not channel.startswith("slave/"):
                raise Rejected("unknown_channel", channel[:64])
            msg = decode(name, payload)
            with self._lock:
                key = (source_zid, name)
                last = self._last_seq.get(key)
                if last is not None and msg["seq"] <= last:
                    raise Rejected("out_of_order", f"seq {msg['seq']} <= {last}")
                self._last_seq[key] = msg["seq"]
                self.accepted += 1
            return msg
        except _Early:
            raise Rejected("no_slave", "no slave session token (yet)") from None
        except Rejected as exc:
            self._count(channel, exc.reason, followed is not None and source_zid == followed)
            raise
        except Exception as exc:  # anything unforeseen in a hostile payload is a rejection too
            self._count(channel, f"internal_{type(exc).__name__}", False)
            raise Rejected("internal", type(exc).__name__) from None

    def _count(self, channel: str, reason: str, from_followed: bool) -> None:
        now = self.clock()
        with self._lock:
            per = self._rejected.setdefault(channel[:64], {})
            per[reason] = per.get(reason, 0) + 1
            self._pending[(channel[:64], reason)] = self._pending.get((channel[:64], reason), 0) + 1
            if from_followed and channel == "slave/feedback":
                q = self._bad_feedback
                q.append(now)
                while q and now - q[0] > self.burst_window:
                    q.popleft()
                # one publisher's ordered stream never goes back: a second writer under its id
                if len(q) >= self.burst_count or reason == "out_of_order":
                    self._suspect_until = now + self.hold

    # ------------------------------------------------------------------ reading
    def _settle_early(self) -> None:
        """Early messages of sessions that are not the followed slave count as rejected."""
        followed = next(iter(self._alive), None)
        if followed is None:
            return
        for zid, tally in self._early.items():
            if zid == followed:
                continue
            for (channel, reason), n in tally.items():
                per = self._rejected.setdefault(channel, {})
                per[reason] = per.get(reason, 0) + n
                self._pending[(channel, reason)] = self._pending.get((channel, reason), 0) + n
        self._early.clear()

    @property
    def rejected(self) -> dict[str, dict[str, int]]:
        """Channel → reason → count, since the start."""
        with self._lock:
            self._settle_early()
            return {k: dict(v) for k, v in self._rejected.items()}

    def drain(self) -> list[tuple[str, str, int]]:
        """(channel, reason, count) rejected since the previous call."""
        with self._lock:
            self._settle_early()
            out = [(c, r, n) for (c, r), n in self._pending.items()]
            self._pending.clear()
        return out

    def feedback_suspect(self) -> bool:
        """True while a burst of invalid feedback from the followed slave is recent."""
        with self._lock:
            return self.clock() < self._suspect_until
