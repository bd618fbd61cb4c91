"""The master's Zenoh side: targets and commands out, slave state in.

``MasterLink`` publishes ``master/servo`` (real-time priority, express, drop under
congestion: a newer target replaces a late one) and ``master/command`` (reliable, blocking:
an e-stop must not be dropped), declares ``alive/master``, subscribes every ``slave/*``
channel and ``alive/slave``, and keeps the newest of each. Every message in and out goes to
``on_message(channel, stamp_ns, payload)`` (the session log). Link latency is the
servo → measured round trip: the slave echoes the newest servo ``seq`` it acted on and how
long it held it before publishing (``servo_dwell``), so the network round trip is
``receipt − send − dwell``. A gap in the measured stream is filled from the slave's
``slave/measured_history`` (a query off the callback thread); the recovered messages go to the
log just before the one that revealed the gap, so the log reads in sequence.

Commanding needs the slave's lease (:mod:`slave.lease`): :meth:`MasterLink.acquire` asks for it
on ``master/lease`` and waits for the answer on ``slave/lease`` (a refusal raises :class:`LeaseRefused` naming who commands), a thread renews it every quarter of
its lifetime, and :meth:`close` gives it back. Only a master holding the lease declares
``alive/master`` (a refused console leaving must not look like the commanding master leaving).
Each lease request carries the master's send time and its estimate of its clock minus the
slave's (:mod:`master.clocksync`), so the slave judges target ages on its own clock. A first
command acquires the lease if that has not been done (waiting for it); a first streamed target
starts acquiring it in the background (the sender's loop never waits).

A command is sent again, with the same ``seq`` and a fresh ``stamp``, until the slave's
``measured.command_seq`` shows it arrived (a lossy link such as Zenoh over UDP may drop one
message): the slave's sequence check acts on the first copy that arrives and refuses the
others as out of order (counted like any refusal), so a command acts once. A newer command
replaces an unacknowledged one; after ``COMMAND_ACK_TIMEOUT_S`` the link gives up and counts
it in ``stats.commands_unacknowledged``.
"""
from __future__ import annotations

import getpass
import json
import os
import secrets
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from master.clocksync import ClockFilter, clock_sample
from master.inbound import InboundGuard
from shared.contract.keys import Keys
from shared.contract.messages import MEASURED_HISTORY, Rejected, decode, encode
from shared.contract.validation import Sequencer

ACQUIRE_EXCHANGES = 4
"""Lease exchanges when acquiring: the first measures the clock, the later ones refine and report it."""
EXCHANGE_TIMEOUT_S = 0.5
"""One lease exchange is given up (and retried) after this long: a request or reply may be lost."""
RENEWAL_TIMEOUT_MIN_S = 0.05
"""A lease renewal waits at least this long for its answer before asking again, s."""
RETRY_AFTER_S = 1.0
"""After a refused or unanswered lease request, sending does not ask again for this long."""
COMMAND_RESEND_MIN_S = 0.1
"""An unacknowledged command is sent again after this long, or three round trips if longer."""
COMMAND_ACK_TIMEOUT_S = 2.0
"""A command not acknowledged within this long is given up (and counted)."""
RECOVERY_TIMEOUT_S = 0.5
"""How long a ``slave/measured_history`` query for a gap's messages may take."""


def live_slaves(session, timeout: float = 1.0) -> list[str]:
    """The catheter ids whose slave's liveliness token is up now (sorted)."""
    from shared.contract.keys import ALL_ALIVE_SLAVES
    ids = set()
    for reply in session.liveliness().get(ALL_ALIVE_SLAVES, timeout=timeout):
        if reply.ok is not None:
            cid = Keys.id_of(str(reply.ok.key_expr))
            if cid is not None:
                ids.add(cid)
    return sorted(ids)


class LeaseRefused(ValueError):
    """The slave refused this master the lease (another master commands the catheter)."""


def default_master_name() -> str:
    """``user@host pid N``: how a refused console learns who commands."""
    try:
        user = getpass.getuser()
    except Exception:
        user = "unknown"
    return f"{user}@{socket.gethostname()} pid {os.getpid()}"

Recorder = Callable[[str, int, bytes], None]


@dataclass
class LinkStats:
    measured_received: int = 0
    measured_gaps: int = 0
    """Measured messages missing from the sequence (and not recovered from the slave's history)."""
    measured_recovered: int = 0
    """Measured messages missed on the link and fetched from ``slave/measured_history``."""
    malformed: int = 0
    events: int = 0
    commands_resent: int = 0
    """Copies of commands sent again because no acknowledgement had come."""
    commands_unacknowledged: int = 0
    """Commands given up after ``COMMAND_ACK_TIMEOUT_S`` without an acknowledgement."""


class MasterLink:
    def __init__(self, session, keys: Keys, *, on_message: Recorder | None = None,
                 clock: Callable[[], float] = time.time, rtt_history: int = 200_000,
                 name: str | None = None) -> None:
        import zenoh

        self.session = session
        self.keys = keys
        self.clock = clock
        self.holder = secrets.token_hex(8)
        """This master's lease holder id (sent with every target and command)."""
        self.name = name or default_master_name()
        self.lease_granted = False
        self.lease_ttl: float | None = None
        self.lease_lost: str | None = None
        """Why a lease held earlier was lost (None while held or never held)."""
        self.clock_filter = ClockFilter()
        self._lease_lock = threading.Lock()
        self._next_try = 0.0
        self._renewer: threading.Thread | None = None
        self._acquirer: threading.Thread | None = None
        self._stop = threading.Event()
        self._token = None
        self._lease_cv = threading.Condition()
        self._lease_reply: tuple[dict, float] | None = None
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
        self._pending_command: dict | None = None
        """The newest unacknowledged command: ``msg``, ``first`` and ``last`` send (monotonic s)."""
        self._command_answered: int | None = None
        self._commands_acked: deque[int] = deque(maxlen=64)
        self._command_cv = threading.Condition()
        self._resender: threading.Thread | None = None
        self._gaps: deque[tuple[int, int, int]] = deque(maxlen=64)
        """Gaps to fetch from the slave's history: (first seq, last seq, log time ns of the next)."""
        self._gaps_cv = threading.Condition()
        self._gaps_in_flight = 0
        self._recoverer: threading.Thread | None = None
        self.rtt: deque[float] = deque(maxlen=rtt_history)
        """Network round trips, s (dwell removed)."""
        self.rtt_raw: deque[float] = deque(maxlen=rtt_history)
        """Send → measured receipt, s (includes the slave's wait for its next tick)."""
        self._last_measured_seq: int | None = None
        self._last_acked: int | None = None
        self.servo_sent = 0
        self.refusals: dict[str, int] = {}
        """What the slave refused of ours, per cause (its ``rejected`` events' reasons) → count."""
        self.on_refusal: Callable[[str, str], None] | None = None
        """Called with (cause, full reason) the first time the slave refuses for a cause."""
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
        self._pub_lease = session.declare_publisher(keys.lease_request, priority=zenoh.Priority.INTERACTIVE_HIGH,
                                                    congestion_control=zenoh.CongestionControl.BLOCK)
        self._subs = [session.declare_subscriber(keys.slave_all, self._on_sample),
                      session.liveliness().declare_subscriber(keys.alive_slave, self._on_slave_alive, history=True),
                      session.liveliness().declare_subscriber(keys.alive_slave_session("*"), self._on_slave_session,
                                                              history=True)]
        # no alive/master token yet: only the lease holder declares it (acquire), after its subscribers

    # ------------------------------------------------------------------ lease and clock
    def _lease_exchange(self, op: str, timeout: float) -> dict:
        """One request on ``master/lease`` and its answer on ``slave/lease`` (a clock sample is taken)."""
        best = self.clock_filter.best()
        req = self._seq.stamp("lease_request", {
            "op": op, "holder": self.holder, "name": self.name[:128],
            "offset": best.offset if best else None, "rtt": best.rtt if best else None})
        with self._lease_cv:
            self._lease_reply = None
            req["t0"] = t0 = self.clock()
            payload = encode("lease_request", req)
            self._pub_lease.put(payload)
            self._record("master/lease", payload)
            answered = self._lease_cv.wait_for(
                lambda: self._lease_reply is not None and self._lease_reply[0].get("t0") == t0, timeout)
            if not answered:
                raise ValueError(f"lease: no answer on {self.keys.lease} within {timeout} s")
            body, t3 = self._lease_reply
        self.clock_filter.add(clock_sample(t0, float(body["t1"]), t3))
        return body

    def _on_lease_reply(self, msg: dict) -> None:
        t3 = self.clock()
        if msg.get("holder") != self.holder:
            return  # the answer to another master
        with self._lease_cv:
            self._lease_reply = (msg, t3)
            self._lease_cv.notify_all()

    def acquire(self, timeout: float = 2.0) -> dict:
        """Take the lease (and measure the clock offset); the last reply. Raises
        :class:`LeaseRefused` when another master holds it, ValueError when no slave answers."""
        deadline = time.monotonic() + timeout
        with self._lease_lock:
            body: dict = {}
            granted = 0
            while granted < ACQUIRE_EXCHANGES:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    if granted:
                        break  # the renewals refine the clock
                    raise ValueError(f"lease: no answer on {self.keys.lease} within {timeout} s")
                try:
                    body = self._lease_exchange("acquire", min(remaining, EXCHANGE_TIMEOUT_S))
                except ValueError:
                    continue  # lost on the way: ask again
                granted += 1
                if not body["granted"]:
                    self._next_try = time.monotonic() + RETRY_AFTER_S
                    raise LeaseRefused(f"catheter {self.keys.catheter_id} refused this console: "
                                       f"{body.get('reason') or 'lease not granted'}; one commanding master "
                                       "per catheter")
            self.lease_ttl = float(body["ttl"])
            if not self.lease_granted:
                self.lease_granted = True
                self.lease_lost = None
                if self._token is None:
                    self._token = self.session.liveliness().declare_token(self.keys.alive_master)
            if self._renewer is None:
                self._renewer = threading.Thread(target=self._renew_loop, name="lease-renewal", daemon=True)
                self._renewer.start()
            return body

    def _renew_loop(self) -> None:
        """Renew the lease every quarter of its lifetime. An unanswered exchange is asked again at
        once, with a timeout of a few round trips: waiting out a long timeout and then the quarter
        again would let one lost datagram on a lossy link run the lease out."""
        last_renewed = time.monotonic()
        wait = (self.lease_ttl or 1.0) / 4.0
        while not self._stop.wait(wait):
            ttl = self.lease_ttl or 1.0
            wait = ttl / 4.0
            if not self.lease_granted:
                last_renewed = time.monotonic()
                continue
            try:
                body = self._lease_exchange("acquire", self._renewal_timeout(ttl))
            except Exception as exc:  # unanswered (ValueError): ask again now; unsent (a closed session): later
                if time.monotonic() - last_renewed > ttl:
                    self.lease_lost = f"lease renewal unanswered: {exc}"
                wait = 0.0 if isinstance(exc, ValueError) else ttl / 4.0
                continue
            last_renewed = time.monotonic()
            if not body["granted"]:
                self.lease_granted = False
                self.lease_lost = body.get("reason") or "lease not renewed"

    def _renewal_timeout(self, ttl: float) -> float:
        """How long one renewal waits for its answer, s: three of the best round trips measured,
        at least ``RENEWAL_TIMEOUT_MIN_S``, at most a quarter of the lease's lifetime."""
        best = self.clock_filter.best()
        rtt = best.rtt if best else EXCHANGE_TIMEOUT_S
        return min(ttl / 4.0, max(RENEWAL_TIMEOUT_MIN_S, 3.0 * rtt))

    def clock_offset(self) -> float | None:
        """This master's clock minus the slave's, s (None before the first exchange)."""
        best = self.clock_filter.best()
        return best.offset if best else None

    def _ensure_lease(self, wait: bool) -> None:
        """Acquire the lease if it is not held: waiting for it (a command), or in the background
        (the streamed targets must never stall the sender's loop; they are refused until then)."""
        if self.lease_granted or self._stop.is_set() or not self.slave_alive or time.monotonic() < self._next_try:
            return
        if wait:
            self._acquire_quietly()
        elif self._acquirer is None or not self._acquirer.is_alive():
            self._acquirer = threading.Thread(target=self._acquire_quietly, name="lease-acquire", daemon=True)
            self._acquirer.start()

    def _acquire_quietly(self) -> None:
        try:
            self.acquire()
        except ValueError:
            self._next_try = time.monotonic() + RETRY_AFTER_S

    # ------------------------------------------------------------------ out
    def send_servo(self, mode: str, value: float, motion_compensation: bool, clutch: bool = False) -> dict:
        self._ensure_lease(wait=False)
        msg = self._seq.stamp("servo", {"mode": mode, "value": float(value),
                                        "motion_compensation": bool(motion_compensation), "clutch": bool(clutch),
                                        "lease": self.holder})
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
        """Send a discrete command (``enable``, ``disable``, ``estop``, ``reset``); it is sent
        again until acknowledged (see the module's docstring). Returns the message sent."""
        self._ensure_lease(wait=True)
        msg = self._seq.stamp("command", {"command": command, "lease": self.holder})
        self._put_command(msg)
        now = time.monotonic()
        with self._command_cv:
            self._pending_command = {"msg": msg, "first": now, "last": now}
        if self._resender is None or not self._resender.is_alive():
            self._resender = threading.Thread(target=self._resend_commands, name="command-resend", daemon=True)
            self._resender.start()
        return msg

    def wait_command_acked(self, msg: dict, timeout: float) -> bool:
        """Wait until the slave has answered ``msg`` (a :meth:`send_command` result: acted on it
        or refused it, the refusal on ``slave/event``); True when it has."""
        with self._command_cv:
            return self._command_cv.wait_for(lambda: msg["seq"] in self._commands_acked, timeout)

    def _put_command(self, msg: dict) -> None:
        payload = encode("command", msg)
        self._pub_command.put(payload)
        self._record("master/command", payload)

    def _resend_commands(self) -> None:
        while not self._stop.wait(0.02):
            now = time.monotonic()
            interval = max(COMMAND_RESEND_MIN_S, 3.0 * self.rtt[-1]) if self.rtt else COMMAND_RESEND_MIN_S
            with self._command_cv:
                p = self._pending_command
                if p is None or now - p["last"] < interval:
                    continue
                if now - p["first"] > COMMAND_ACK_TIMEOUT_S:
                    self._pending_command = None
                    self.stats.commands_unacknowledged += 1
                    continue
                p["last"] = now
                msg = {**p["msg"], "stamp": self.clock()}  # same seq: the slave acts on one copy
            self.stats.commands_resent += 1
            self._put_command(msg)

    def send_raw(self, channel: str, payload: bytes) -> None:
        """Put an arbitrary payload on a master channel (tests and tools; no validation), reliably."""
        import zenoh
        self.session.put(f"{self.keys.prefix}/{channel}", payload, congestion_control=zenoh.CongestionControl.BLOCK)

    # ------------------------------------------------------------------ in
    def _record(self, channel: str, payload: bytes, stamp_ns: int | None = None) -> int:
        """Log a message (at ``stamp_ns``, default now); returns the log time used, ns."""
        stamp_ns = time.time_ns() if stamp_ns is None else stamp_ns
        if self.on_message is not None:
            self.on_message(channel, stamp_ns, payload)
        return stamp_ns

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
        logged_ns = self._record(channel, payload)
        with self._lock:
            self.latest[name] = msg
            self.received_at[name] = time.monotonic()
            if name == "measured":
                self._on_measured(msg, t, logged_ns)
            elif name == "lease":
                self._on_lease_reply(msg)
            elif name == "event":
                self.stats.events += 1
                self.events.append(msg)
                if msg.get("kind") == "rejected":
                    self._tally_refusal(msg)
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

    def _on_measured(self, msg: dict, t: float, logged_ns: int) -> None:
        self.stats.measured_received += 1
        seq = msg["seq"]
        if self._last_measured_seq is not None and seq > self._last_measured_seq + 1:
            self.stats.measured_gaps += seq - self._last_measured_seq - 1
            self._fetch_gap(self._last_measured_seq + 1, seq - 1, logged_ns)
        self._last_measured_seq = seq
        command_seq = msg.get("command_seq")
        if command_seq is not None and command_seq != self._command_answered:
            self._command_answered = command_seq  # another master's refused command may show here
            with self._command_cv:
                p = self._pending_command
                if p is not None and command_seq == p["msg"]["seq"]:
                    self._pending_command = None
                    self._commands_acked.append(command_seq)
                    self._command_cv.notify_all()
        acked = msg.get("servo_seq")
        if acked is not None and acked != self._last_acked:
            self._last_acked = acked
            sent = self._sent.pop(acked, None)
            if sent is not None:
                raw = t - sent
                self.rtt_raw.append(raw)
                self.rtt.append(max(raw - float(msg.get("servo_dwell") or 0.0), 0.0))

    def _fetch_gap(self, first: int, last: int, next_logged_ns: int) -> None:
        """Queue a gap for the recovery thread (a query must not run on Zenoh's callback thread)."""
        with self._gaps_cv:
            self._gaps.append((first, last, next_logged_ns))
            self._gaps_cv.notify()
        if self._recoverer is None or not self._recoverer.is_alive():
            self._recoverer = threading.Thread(target=self._recover_gaps, name="measured-recovery", daemon=True)
            self._recoverer.start()

    def _recover_gaps(self) -> None:
        import zenoh
        while not self._stop.is_set():
            with self._gaps_cv:
                if not self._gaps:
                    self._gaps_cv.wait(0.2)
                    continue
                first, last, next_ns = self._gaps.popleft()
                first = max(first, last - MEASURED_HISTORY + 1)  # what the slave can still have
                self._gaps_in_flight += 1
            want = set(range(first, last + 1))
            try:
                # every reply has the same key: no consolidation, or only the latest would come
                replies = self.session.get(f"{self.keys.measured_history}?from={first};to={last}",
                                           consolidation=zenoh.ConsolidationMode.NONE, timeout=RECOVERY_TIMEOUT_S)
                for reply in replies:
                    replier = reply.replier_id
                    if reply.ok is None or replier is None or str(replier.zid) != self.inbound.followed:
                        continue  # only the session that speaks for the catheter
                    payload = reply.ok.payload.to_bytes()
                    try:
                        seq = decode("measured", payload)["seq"]
                    except Rejected:
                        self.stats.malformed += 1
                        continue
                    if seq not in want:
                        continue
                    want.discard(seq)
                    # logged just before the message that revealed the gap, in sequence order
                    self._record("slave/measured", payload, next_ns - (last - seq + 1))
                    with self._lock:
                        self.stats.measured_gaps -= 1
                        self.stats.measured_recovered += 1
            except Exception:
                pass  # the slave is gone or the link is cut: the gap stays counted
            finally:
                with self._gaps_cv:
                    self._gaps_in_flight -= 1
                    self._gaps_cv.notify_all()

    def wait_recovered(self, timeout: float = 1.0) -> bool:
        """Wait (up to ``timeout`` s) until every gap seen so far has been asked for; True then."""
        with self._gaps_cv:
            return self._gaps_cv.wait_for(lambda: not self._gaps and not self._gaps_in_flight, timeout)

    def _tally_refusal(self, msg: dict) -> None:
        reasons = msg.get("reasons")
        if not isinstance(reasons, dict) or not reasons:
            reasons = {str(msg.get("reason", "")).split(":", 1)[0][:96]: int(msg.get("count") or 1)}
        for cause, n in reasons.items():
            first = cause not in self.refusals
            self.refusals[cause] = self.refusals.get(cause, 0) + int(n)
            if first and self.on_refusal is not None:
                self.on_refusal(cause, str(msg.get("reason", cause)))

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
        self._stop.set()
        if self._acquirer is not None:
            self._acquirer.join(timeout=3.0)
        if self._renewer is not None:
            self._renewer.join(timeout=2.0)
        for thread in (self._resender, self._recoverer):
            if thread is not None:
                thread.join(timeout=1.0)
        if self.lease_granted:
            try:
                self._lease_exchange("release", 0.5)
            except Exception:
                pass  # the slave drops the lease with our liveliness token anyway
            self.lease_granted = False
        for s in self._subs:
            s.undeclare()
        if self._token is not None:
            self._token.undeclare()
        self._pub_servo.undeclare()
        self._pub_command.undeclare()
        self._pub_lease.undeclare()
