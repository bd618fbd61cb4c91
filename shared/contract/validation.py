"""Validation on receipt: raw ``master/servo`` / ``master/command`` payloads → the typed
objects of :mod:`shared.contract.targets`, or :class:`~shared.contract.messages.Rejected`.

Order of checks: size, UTF-8, JSON (no NaN/Infinity literals, no overflow to inf), schema
(types, required fields, enums, ranges, version), age (stamp vs receiver's wall clock), sequence
(strictly increasing per key), and the receiver's ``authorize`` hook (the slave's lease: is the
sender the commanding master?). The age is judged on the receiver's clock: the sender's
stamp is first moved onto it by ``clock_offset`` (the sender's clock minus the receiver's, as
the lease exchange measures it), so sites need no synchronised wall clocks. A rejected message changes no state here either:
its sequence number is not remembered.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from shared.contract.messages import Rejected, decode
from shared.contract.targets import Command, CommandKind, Mode, ServoTarget


@dataclass
class InboundValidator:
    """Stateful checker for what the slave receives from the master.

    ``max_age``: a message older than this (s, receiver clock − sender stamp) is stale.
    ``max_future``: a stamp further ahead than this (s) is rejected (clock skew or forgery).
    ``clock``: the receiver's wall clock, s (``time.time``).
    ``clock_offset``: the sender's clock minus the receiver's, s (0 until measured).
    """

    max_age: float = 0.1
    max_future: float = 0.05
    clock: Callable[[], float] = time.time
    clock_offset: float = 0.0
    authorize: Callable[[str, dict], str | None] | None = None
    """(key, message) → why this sender may not send it, or None; refusals raise ``Rejected("lease")``."""
    _last_seq: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.max_age > 0:
            raise ValueError(f"max_age: must be > 0 s, got {self.max_age}")
        if not self.max_future >= 0:
            raise ValueError(f"max_future: must be >= 0 s, got {self.max_future}")

    def reset_sequence(self) -> None:
        """Forget the sequence numbers seen (a new master session started)."""
        self._last_seq.clear()

    def _check_time_and_seq(self, key: str, msg: dict) -> None:
        """Age, order and sender of a well-formed message; a refusal carries its ``seq``."""
        seq = int(msg["seq"])
        age = self.clock() - (float(msg["stamp"]) - self.clock_offset)
        if age > self.max_age:
            raise Rejected("stale", f"{key} age {age * 1e3:.1f} ms > {self.max_age * 1e3:.0f} ms", seq)
        if age < -self.max_future:
            raise Rejected("future", f"{key} stamp {-age * 1e3:.1f} ms ahead", seq)
        last = self._last_seq.get(key)
        if last is not None and seq <= last:
            raise Rejected("out_of_order", f"{key} seq {seq} <= last {last}", seq)
        if self.authorize is not None:
            refused = self.authorize(key, msg)
            if refused is not None:
                raise Rejected("lease", refused, seq)
        self._last_seq[key] = seq

    def servo(self, payload: bytes) -> ServoTarget:
        """Validate a ``master/servo`` payload."""
        msg = decode("servo", payload)
        self._check_time_and_seq("servo", msg)
        return ServoTarget(mode=Mode(msg["mode"]), value=float(msg["value"]),
                           motion_compensation=bool(msg["motion_compensation"]),
                           seq=int(msg["seq"]), stamp=float(msg["stamp"]), lease=msg.get("lease"))

    def command(self, payload: bytes) -> Command:
        """Validate a ``master/command`` payload."""
        msg = decode("command", payload)
        self._check_time_and_seq("command", msg)
        return Command(command=CommandKind(msg["command"]), seq=int(msg["seq"]), stamp=float(msg["stamp"]),
                       lease=msg.get("lease"))


class Sequencer:
    """Stamps outgoing messages: ``v``, increasing ``seq``, ``stamp`` (s, wall clock)."""

    def __init__(self, clock: Callable[[], float] = time.time, start: int = 0):
        self._clock = clock
        self._next: dict[str, int] = {}
        self._start = start

    def stamp(self, key: str, body: dict) -> dict:
        from shared.contract.messages import SCHEMA_VERSION
        seq = self._next.get(key, self._start)
        self._next[key] = seq + 1
        return {"v": SCHEMA_VERSION, "seq": seq, "stamp": self._clock(), **body}
