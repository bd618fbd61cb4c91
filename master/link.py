"""The master's Zenoh side: targets and commands out, slave state in.

``MasterLink`` publishes ``master/servo`` (real-time priority, express, drop under
congestion: a newer target replaces a late one) and ``master/command`` (reliable, blocking:
an e-stop must not be dropped), declares ``alive/master``, subscribes every ``slave/*``
channel and ``alive/slave``, and keeps the newest of each. Every message in and out goes to
``on_message(channel, stamp_ns, payload)`` (the session log). Link latency is the
servo → measured round trip: the slave echoes the newest servo ``seq`` it acted on and how
long it held it before publishing (``servo_dwell``), so the network round trip is
``receipt − send − dwell``.
"""
from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from master.inbound import InboundGuard
from shared.contract.keys import Keys
from shared.contract.messages import Rejected, encode
from shared.contract.validation import Sequencer

Recorder = Callable[[str, int, bytes], None]


@dataclass
class LinkStats:
    measured_received: int = 0
    measured_gaps: int = 0
    """Measured messages missing from the sequence."""
    malformed: int = 0
    events: int = 0


class MasterLink:
    def __init__(self, session, keys: Keys, *, on_message: Recorder | None = None,
                 clock: Callable[[], float] = time.time, rtt_history: int = 200_000) -> None:
        import zenoh

        self.session = session
        self.keys = keys
        self.clock = clock
        self.on_message = on_message
        # seq starts at the µs wall clock: a restarted master never reuses a sequence number
        self._seq = Sequencer(clock=clock, start=int(clock() * 1e6))
        self._lock = threading.Lock()
        self.latest: dict[str, dict] = {}
        self.received_at: dict[str, float] = {}
        """Message name → ``time.monotonic()`` of its newest receipt."""
        self.events: deque[dict] = deque(maxlen=1000)
        self.stats = LinkStats()
        self._sent: dict[int, float] = {}
        self.rtt: deque[float] = deque(maxlen=rtt_history)
        """Network round trips, s (dwell removed)."""
        self.rtt_raw: deque[float] = deque(maxlen=rtt_history)
        """Send → measured receipt, s (includes the slave's wait for its next tick)."""
        self._last_measured_seq: int | None = None
        self._last_acked: int | None = None
        self.servo_sent = 0
        self.slave_alive = False
        self.slave_lost_count = 0
        self.slave_insecure: str | None = None
        """The reason, when the slave says it runs ``--insecure`` (its ``insecure`` event)."""
        self.inbound = InboundGuard()
        """Checks and counts every ``slave/*`` message (:mod:`master.inbound`)."""
        self._next_event_flush = 0.0

        self._pub_servo = session.declare_publisher(keys.servo, priority=zenoh.Priority.REAL_TIME, express=True,
                                                    congestion_control=zenoh.CongestionControl.DROP)
        self._pub_command = session.declare_publisher(keys.command, priority=zenoh.Priority.INTERACTIVE_HIGH,
                                                      congestion_control=zenoh.CongestionControl.BLOCK)
        self._subs = [session.declare_subscriber(keys.slave_all, self._on_sample),
                      session.liveliness().declare_subscriber(keys.alive_slave, self._on_slave_alive, history=True),
                      session.liveliness().declare_subscriber(keys.alive_slave_session("*"), self._on_slave_session,
                                                              history=True)]
        # the token last: a slave that sees the master can already reach its subscribers
        self._token = session.liveliness().declare_token(keys.alive_master)

    # ------------------------------------------------------------------ out
    def send_servo(self, mode: str, value: float, motion_compensation: bool, clutch: bool = False) -> dict:
        msg = self._seq.stamp("servo", {"mode": mode, "value": float(value),
                                        "motion_compensation": bool(motion_compensation), "clutch": bool(clutch)})
        payload = encode("servo", msg)
        t = time.perf_counter()
        with self._lock:
            self._sent[msg["seq"]] = t
            if len(self._sent) > 5000:
                for k in sorted(self._sent)[:1000]:
                    del self._sent[k]
        self._pub_servo.put(payload)
        self.servo_sent += 1
        self._record("master/servo", payload)
        return msg

    def send_command(self, command: str) -> dict:
        msg = self._seq.stamp("command", {"command": command})
        payload = encode("command", msg)
        self._pub_command.put(payload)
        self._record("master/command", payload)
        return msg

    def send_raw(self, channel: str, payload: bytes) -> None:
        """Put an arbitrary payload on a master channel (tests and tools; no validation), reliably."""
        import zenoh
        self.session.put(f"{self.keys.prefix}/{channel}", payload, congestion_control=zenoh.CongestionControl.BLOCK)

    # ------------------------------------------------------------------ in
    def _record(self, channel: str, payload: bytes) -> None:
        if self.on_message is not None:
            self.on_message(channel, time.time_ns(), payload)

    def _on_sample(self, sample) -> None:
        t = time.perf_counter()
        payload = sample.payload.to_bytes()
        try:
            channel = self.keys.channel(str(sample.key_expr))
        except ValueError:
            return
        info = sample.source_info
        try:
            msg = self.inbound.check(channel, str(info.source_id.zid) if info is not None else None, payload)
        except Rejected as exc:
            if exc.reason not in ("unattributed", "no_slave", "foreign_publisher", "unknown_channel", "out_of_order"):
                self.stats.malformed += 1
            return
        name = channel.split("/", 1)[1]
        self._record(channel, payload)
        with self._lock:
            self.latest[name] = msg
            self.received_at[name] = time.monotonic()
            if name == "measured":
                self._on_measured(msg, t)
            elif name == "event":
                self.stats.events += 1
                self.events.append(msg)
                if msg.get("kind") == "insecure":
                    self.slave_insecure = str(msg.get("reason"))

    def _on_slave_session(self, sample) -> None:
        import zenoh
        zid = str(sample.key_expr).rsplit("/", 1)[1]
        was = self.inbound.followed
        self.inbound.token(zid, sample.kind != zenoh.SampleKind.DELETE)
        if self.inbound.followed != was:
            with self._lock:
                self._last_measured_seq = None  # a new slave session numbers from its own start

    def feedback_suspect(self) -> bool:
        """A burst of invalid ``slave/feedback`` just arrived: render the feedback as stale."""
        return self.inbound.feedback_suspect()

    def flush_inbound_events(self, now: float, period: float = 0.2) -> list[dict]:
        """At most every ``period`` s: the ``slave/*`` rejections since the last flush, as
        ``inbound_rejected`` events (one per channel and reason, with ``count``), recorded on
        the log's ``master/event`` channel. Returns them."""
        if now < self._next_event_flush:
            return []
        self._next_event_flush = now + period
        out = []
        for channel, reason, count in self.inbound.drain():
            ev = self._seq.stamp("master_event", {
                "kind": "inbound_rejected", "reason": reason, "key": f"{self.keys.prefix}/{channel}",
                "channel": channel, "count": count, "followed": self.inbound.followed})
            out.append(ev)
            self._record("master/event", json.dumps(ev).encode())
        return out

    def _on_measured(self, msg: dict, t: float) -> None:
        self.stats.measured_received += 1
        seq = msg["seq"]
        if self._last_measured_seq is not None and seq > self._last_measured_seq + 1:
            self.stats.measured_gaps += seq - self._last_measured_seq - 1
        self._last_measured_seq = seq
        acked = msg.get("servo_seq")
        if acked is not None and acked != self._last_acked:
            self._last_acked = acked
            sent = self._sent.pop(acked, None)
            if sent is not None:
                raw = t - sent
                self.rtt_raw.append(raw)
                self.rtt.append(max(raw - float(msg.get("servo_dwell") or 0.0), 0.0))

    def _on_slave_alive(self, sample) -> None:
        import zenoh
        alive = sample.kind != zenoh.SampleKind.DELETE
        if self.slave_alive and not alive:
            self.slave_lost_count += 1
        self.slave_alive = alive

    def snapshot(self) -> dict[str, dict]:
        with self._lock:
            return dict(self.latest)

    def latency(self) -> float | None:
        """Newest network round trip, s."""
        with self._lock:
            return self.rtt[-1] if self.rtt else None

    def query(self, what: str, timeout: float = 2.0) -> dict:
        """Ask the slave's ``config`` or ``calibration`` queryable; ValueError when none answers."""
        key = {"config": self.keys.config, "calibration": self.keys.calibration}[what]
        for reply in self.session.get(key, timeout=timeout):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
            raise ValueError(f"{what}: slave replied with an error: {reply.err.payload.to_string()}")
        raise ValueError(f"{what}: no reply from the slave within {timeout} s")

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self._token.undeclare()
        self._pub_servo.undeclare()
        self._pub_command.undeclare()
