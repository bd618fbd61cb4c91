"""The slave's Zenoh endpoint around :class:`slave.core.SlaveCore`.

Subscribes ``master/servo`` and ``master/command``; every payload is validated on receipt
(:class:`shared.contract.validation.InboundValidator`) in Zenoh's callback thread, and only
the typed result is queued for the loop thread. ``tick(now)`` (called by the fixed-rate
loop) hands queued targets/commands/rejections to the core, runs one core tick and publishes
``slave/measured``, ``slave/feedback`` (real-time priority, express), ``slave/shape`` (at
camera rate) and ``slave/event``. It declares ``alive/slave`` and watches ``alive/master``:
when the master's token goes away the core is told (safe hold). Queryables answer
``slave/config``, ``slave/calibration`` and ``slave/measured_history`` (the last
``shared.contract.messages.MEASURED_HISTORY`` ``slave/measured`` payloads as published, one
reply each, for the seqs ``from``..``to`` the selector asks: a master fills a gap in its stream
from it). Lease requests on ``master/lease`` are answered on ``slave/lease`` (:mod:`slave.lease`: one commanding master at a time; put, not queried, so the
access-control rules that let only a catheter's master identity publish on its ``master/*``
decide who may ask; the requests also carry the master's clock offset, which moves target
stamps onto the slave's clock before their age is judged). Inputs from anyone but the lease holder are
rejected (an e-stop is obeyed from anyone).

``recorder`` (the black box, :class:`slave.blackbox.BlackBox`) receives every input with its
verdict and reason, every published state and event, and the lease and clock events.

Every publisher drops under congestion instead of blocking: a cut link must never stall the
control loop (the watchdog has to fire on time).
"""
from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from shared.contract.keys import Keys
from shared.contract.messages import MEASURED_HISTORY, Rejected, decode, encode
from shared.contract.targets import CommandKind
from shared.contract.validation import InboundValidator, Sequencer
from slave.lease import Lease, offset_plausible

MAX_INBOX_PER_TICK = 500
"""Queued inputs handed to the core per tick; the rest wait (bounded work per tick)."""
MAX_EVENTS_PER_TICK = 200
"""Events published per tick; the rest wait in a bounded backlog."""
EVENT_BACKLOG = 50_000
NOTICE_PERIOD_S = 1.0
"""Standing notices (``insecure``) are published again this often, s."""
MAX_REASONS = 16
"""Distinct reasons tallied in one batched ``rejected`` event."""


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if hasattr(obj, "to_dict"):
        return obj.to_dict()
    return str(obj)


def _clean(obj: Any) -> Any:
    """Replace non-finite floats by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def calibration_body(cal: Any) -> Any:
    """The calibration as JSON-ready data (the ``slave/calibration`` answer and the black box's)."""
    body = cal if cal is None or isinstance(cal, dict) else _jsonable(cal)
    return _clean(json.loads(json.dumps(body, default=_jsonable)))


class SlaveEndpoint:
    """Zenoh side of the slave. ``session``: an open ``zenoh.Session``; ``core``: a SlaveCore.

    ``scene``: static facts for the viewer sent with each shape (``tip_length`` m, ``tissue``
    {"point": [x, y], "normal": [nx, ny]} m), or None. ``clock``: the core's clock (monotonic).
    ``wall_clock``: the slave's wall clock (s) that stamps what it sends and judges the age of what
    it receives (the validator's clock). ``lease``: the lease (a 1 s one by default).
    """

    def __init__(self, session, core, keys: Keys, *, validator: InboundValidator | None = None,
                 scene: dict | None = None, shape_rate_hz: float = 30.0,
                 clock: Callable[[], float] = time.monotonic, wall_clock: Callable[[], float] = time.time,
                 lease: Lease | None = None, recorder=None) -> None:
        import zenoh

        self._zenoh = zenoh
        self.session = session
        self.core = core
        self.keys = keys
        self.validator = validator or InboundValidator(max_age=core.config.limits.watchdog_timeout,
                                                       clock=wall_clock)
        self.scene = scene
        self.clock = clock
        self.wall_clock = wall_clock
        self.lease = lease or Lease()
        self.recorder = recorder
        self.clock_rtt: float | None = None
        """Round trip of the lease holder's clock exchange, s (None before its first estimate)."""
        self._clock_offset_known = False
        self.validator.authorize = self._authorize
        self._seq = Sequencer(clock=wall_clock)
        self._inbox: deque[tuple] = deque()
        self._events: deque[dict] = deque(maxlen=EVENT_BACKLOG)
        self._lock = threading.Lock()  # validator state is touched by Zenoh's callback threads
        self._shape_period = 1.0 / shape_rate_hz
        self._last_shape_time = -1e9
        self._last_shape_id: int | None = None
        self.servo_received = 0
        self.inputs_rejected = 0
        self._last_servo: tuple[int, float] | None = None  # (seq, receipt time on clock)
        self._last_command_seq: int | None = None
        """The newest command answered (acted on or refused, with the reason on ``slave/event``):
        the master's acknowledgement."""
        self.master_alive = False
        self.loop_stats: dict | None = None
        """The control loop's recent statistics (``RateLoop.recent_stats``), published as
        ``slave/measured`` ``loop`` when set (the process refreshes it from another thread)."""
        self._notices: list[dict] = []
        self._lease_pub_lock = threading.Lock()
        self._next_notice = -math.inf
        self.validate_outgoing = False
        """Check every published message against its schema (slow: tests and debugging)."""

        drop = zenoh.CongestionControl.DROP
        self._pub_measured = session.declare_publisher(keys.measured, priority=zenoh.Priority.DATA_HIGH,
                                                       express=True, congestion_control=drop)
        self._pub_feedback = session.declare_publisher(keys.feedback, priority=zenoh.Priority.REAL_TIME,
                                                       express=True, congestion_control=drop)
        self._pub_shape = session.declare_publisher(keys.shape, priority=zenoh.Priority.DATA,
                                                    congestion_control=drop)
        self._pub_event = session.declare_publisher(keys.event, priority=zenoh.Priority.INTERACTIVE_HIGH,
                                                    congestion_control=drop)
        self._subs = [
            session.declare_subscriber(keys.servo, self._on_servo),
            session.declare_subscriber(keys.command, self._on_command),
            session.liveliness().declare_subscriber(keys.alive_master, self._on_master_alive, history=True),
        ]
        self._queryables = [
            session.declare_queryable(keys.config, self._on_config_query),
            session.declare_queryable(keys.calibration, self._on_calibration_query),
            session.declare_queryable(keys.measured_history, self._on_history_query),
        ]
        self._recent_measured: deque[tuple[int, bytes]] = deque(maxlen=MEASURED_HISTORY)
        self._subs.append(session.declare_subscriber(keys.lease_request, self._on_lease_request))
        self._pub_lease = session.declare_publisher(keys.lease, priority=zenoh.Priority.INTERACTIVE_HIGH,
                                                    congestion_control=zenoh.CongestionControl.BLOCK)
        self._token = session.liveliness().declare_token(keys.alive_slave)
        # which session speaks for the catheter: masters drop slave/* from any other (master.inbound)
        self._session_token = session.liveliness().declare_token(keys.alive_slave_session(str(session.zid())))
        self._source_sn: dict[int, int] = {}
        self._source_ids: dict[int, Any] = {}

    # ------------------------------------------------------------ Zenoh callbacks (other threads)
    def _on_servo(self, sample) -> None:
        now = self.clock()
        payload = sample.payload.to_bytes()
        try:
            with self._lock:
                target = self.validator.servo(payload)
        except Rejected as exc:
            self._reject("master/servo", str(exc), now, payload)
            return
        except Exception as exc:  # anything unforeseen in a hostile payload is a rejection too
            self._reject("master/servo", f"internal: {type(exc).__name__}", now, payload)
            return
        self._inbox.append(("target", target, now, payload))

    def _on_command(self, sample) -> None:
        now = self.clock()
        payload = sample.payload.to_bytes()
        try:
            with self._lock:
                cmd = self.validator.command(payload)
        except Rejected as exc:
            self._reject("master/command", str(exc), now, payload, answers=exc.seq)
            return
        except Exception as exc:
            self._reject("master/command", f"internal: {type(exc).__name__}", now, payload)
            return
        self._inbox.append(("command", cmd, now, payload))

    def _reject(self, channel: str, reason: str, now: float, payload: bytes, answers: int | None = None) -> None:
        """Queue a refused input for the loop (counted, reported, recorded); ``answers``: the seq of
        the command the refusal answers (``measured.command_seq``)."""
        self._inbox.append(("rejected", f"{channel} {reason}", now, channel, payload, answers))

    def _authorize(self, key: str, msg: dict) -> str | None:
        """The validator's hook: only the lease holder commands; anyone may stop the catheter."""
        if key == "command" and msg.get("command") == CommandKind.ESTOP.value:
            return None
        refused = self.lease.check(msg.get("lease"), self.clock())
        return refused.split(": ", 1)[1] if refused else None

    def _on_master_alive(self, sample) -> None:
        import zenoh
        if sample.kind == zenoh.SampleKind.DELETE:
            self._inbox.append(("master_lost",))
        else:
            self._inbox.append(("master_seen",))

    def _on_lease_request(self, sample) -> None:
        now, wall = self.clock(), self.wall_clock()
        raw = sample.payload.to_bytes()
        try:
            req = decode("lease_request", raw)
        except Rejected as exc:
            self._reject("master/lease", str(exc), now, raw)
            return
        except Exception as exc:
            self._reject("master/lease", f"internal: {type(exc).__name__}", now, raw)
            return
        holder = req["holder"]
        if req["op"] == "release":
            if self.lease.release(holder):
                self._inbox.append(("lease", f"released by {req.get('name') or holder}", now))
            body = {"granted": False, "ttl": self.lease.ttl, "holder_name": None, "expires_in": None,
                    "reason": "released", "holder": holder, "t0": req.get("t0"), "t1": self.wall_clock()}
        else:
            reply = self.lease.acquire(holder, str(req.get("name") or holder), now)
            if reply.granted:
                self._take_clock_offset(req, wall, now, reply.changed)
                if reply.changed:
                    self._inbox.append(("lease", f"granted to {reply.holder_name}", now))
            else:
                self._inbox.append(("lease", f"refused to {req.get('name') or holder}: {reply.reason}", now))
            body = {"granted": reply.granted, "ttl": reply.ttl, "holder_name": reply.holder_name,
                    "expires_in": reply.expires_in, "reason": reply.reason, "holder": holder, "t0": req.get("t0"),
                    "t1": self.wall_clock()}
        with self._lease_pub_lock:  # replies from several callback threads: one sequence
            self._publish(self._pub_lease, "lease_reply", body)
        self._inbox.append(("lease_request", now, raw, body["granted"] or req["op"] == "release", body["reason"]))

    def _take_clock_offset(self, req: dict, wall: float, now: float, new_holder: bool) -> None:
        """Use the holder's clock-offset estimate when it is plausible (:func:`slave.lease.offset_plausible`)."""
        offset, t0 = req.get("offset"), req.get("t0")
        with self._lock:
            if new_holder:  # a new master: its own sequence numbers and clock
                self.validator.reset_sequence()
                self.validator.clock_offset = 0.0
                self.clock_rtt = None
                self._clock_offset_known = False
                self._inbox.append(("new_master",))
            if offset is None or t0 is None:
                return
            if not offset_plausible(t0, offset, wall, self.validator.max_future):
                self._inbox.append(("lease", f"clock offset {offset:.4f} s implausible: the request would "
                                             "arrive before it was sent; kept the previous one", now))
                return
            first = not self._clock_offset_known
            self.validator.clock_offset = float(offset)
            self.clock_rtt = req.get("rtt")
            self._clock_offset_known = True
        if first:
            self._inbox.append(("lease", f"clock offset {offset:+.4f} s (master minus slave), "
                                         f"round trip {(req.get('rtt') or 0.0) * 1e3:.2f} ms", now))

    def add_notice(self, event: dict) -> None:
        """A standing ``slave/event`` (``kind``, ``reason``): published now, again whenever a
        master appears and every :data:`NOTICE_PERIOD_S` (a console that only watches, holding no
        lease and so no ``alive/master`` token, learns it too), e.g. ``insecure``."""
        self._notices.append(dict(event))
        self._next_notice = -math.inf  # out with the next tick

    def _reply_json(self, query, key: str, body: Any) -> None:
        try:
            payload = json.dumps(_clean(json.loads(json.dumps(body, default=_jsonable))), allow_nan=False)
            query.reply(key, payload)
        except Exception as exc:
            query.reply_err(f"{type(exc).__name__}: {exc}")

    def _on_config_query(self, query) -> None:
        self._reply_json(query, self.keys.config, self.core.config.to_dict())

    def _on_calibration_query(self, query) -> None:
        self._reply_json(query, self.keys.calibration, {"calibration": calibration_body(self.core.calibration)})

    def _on_history_query(self, query) -> None:
        """Reply each kept ``slave/measured`` payload whose seq is in ``from``..``to`` (the
        selector's parameters), oldest first; an error for a selector without both."""
        try:
            lo, hi = int(query.parameters.get("from")), int(query.parameters.get("to"))
        except (ValueError, TypeError):
            query.reply_err("measured_history: the selector needs integer from= and to= parameters")
            return
        for seq, payload in list(self._recent_measured):  # one C-level copy: the loop appends
            if lo <= seq <= hi:
                query.reply(self.keys.measured_history, payload)

    # ------------------------------------------------------------ loop thread
    def _drain_inbox(self, now: float) -> None:
        core = self.core
        rec = self.recorder
        for _ in range(min(len(self._inbox), MAX_INBOX_PER_TICK)):
            item = self._inbox.popleft()
            kind = item[0]
            if kind == "target":
                self.servo_received += 1
                accepted = core.submit_target(item[1], now)
                if accepted:
                    self._last_servo = (item[1].seq, item[2])
                if rec is not None:
                    rec.input("master/servo", item[2], item[3], accepted,
                              None if accepted else core.last_rejection)
            elif kind == "command":
                refused = core.submit_command(item[1], now)
                self._last_command_seq = item[1].seq
                if rec is not None:
                    rec.input("master/command", item[2], item[3], refused is None, refused)
            elif kind == "rejected":
                self.inputs_rejected += 1
                core.note_rejected(item[1], now)
                if item[5] is not None:
                    self._last_command_seq = item[5]  # a command answered by its refusal
                if rec is not None:
                    rec.input(item[3], item[2], item[4], False, item[1])
            elif kind == "master_lost":
                self.master_alive = False
                name = self.lease.drop()
                core.master_lost(now)
                if name is not None:
                    core.note_event("lease", f"dropped: {name}'s liveliness token went away", now)
            elif kind == "master_seen":
                self.master_alive = True
                self._events.extend(dict(n) for n in self._notices)
            elif kind == "lease":
                core.note_event("lease", item[1], item[2])
            elif kind == "new_master":
                core.forget_sequence()
            elif kind == "lease_request":
                if rec is not None:
                    rec.input("master/lease", item[1], item[2], item[3], item[4])

    def _queue_events(self, events) -> None:
        """Faults and commands go out one by one; the rejections of one tick go out as one
        ``rejected`` event with their ``count`` and a tally of ``reasons`` (a flood of hostile
        input must not become a flood of events, yet every rejection is reported)."""
        batch: dict | None = None
        for ev in events:
            if ev.kind != "rejected":
                self._events.append({"kind": ev.kind, "reason": ev.reason, "slave_time": ev.stamp})
                continue
            if batch is None:
                batch = {"kind": "rejected", "reason": ev.reason, "count": 0, "reasons": {}, "slave_time": ev.stamp}
                self._events.append(batch)
            batch["count"] += 1
            key = ev.reason.split(":", 1)[0][:96]  # the cause ("master/servo stale"), not its numbers
            tally = batch["reasons"]
            if key in tally or len(tally) < MAX_REASONS:
                tally[key] = tally.get(key, 0) + 1
            else:
                tally["(other reasons)"] = tally.get("(other reasons)", 0) + 1

    def _publish(self, pub, name: str, body: dict, keep: deque | None = None) -> bytes:
        """Stamp, encode and put ``body``; ``keep`` gets (seq, payload). Returns the payload."""
        msg = self._seq.stamp(name, body)
        try:
            payload = encode(name, msg, validate=self.validate_outgoing)
        except ValueError:  # a NaN/inf somewhere: walk the message only then (hot path)
            payload = encode(name, _clean(msg), validate=self.validate_outgoing)
        # the source info names this session on every sample (Zenoh sets none by itself)
        key = id(pub)
        sn = self._source_sn.get(key, 0) + 1
        self._source_sn[key] = sn
        gid = self._source_ids.get(key)
        if gid is None:
            gid = self._source_ids[key] = pub.id
        pub.put(payload, source_info=self._zenoh.SourceInfo(gid, sn))
        if keep is not None:
            keep.append((msg["seq"], payload))
        return payload

    def tick(self, now: float):
        """One loop iteration: inputs → core.tick → publish. Returns the core's state."""
        self._drain_inbox(now)
        if self._notices and now >= self._next_notice:
            self._next_notice = now + NOTICE_PERIOD_S
            self._events.extend(dict(n) for n in self._notices)
        state = self.core.tick(now)
        self._queue_events(self.core.drain_events())
        rec = self.recorder
        for _ in range(min(len(self._events), MAX_EVENTS_PER_TICK)):
            payload = self._publish(self._pub_event, "event", self._events.popleft())
            if rec is not None:
                rec.event(payload)
        measured = state.measured()
        if self._last_servo is not None:
            measured["servo_seq"] = self._last_servo[0]
            measured["servo_dwell"] = self.clock() - self._last_servo[1]
        # the force estimate and the tip belong to a camera frame taken this long ago (s): lets
        # a client compare the estimate with a reference at the right time on any clock
        measured["tip_age"] = now - state.tip_stamp if state.tip_stamp is not None else None
        measured["servo_received"] = self.servo_received
        measured["command_seq"] = self._last_command_seq
        measured["master_alive"] = self.master_alive
        if self.loop_stats is not None:
            measured["loop"] = self.loop_stats
        measured["lease_holder"] = self.lease.holder_name(now)
        measured["clock_offset"] = self.validator.clock_offset if self._clock_offset_known else None
        measured["clock_rtt"] = self.clock_rtt
        payload = self._publish(self._pub_measured, "measured", measured, keep=self._recent_measured)
        if rec is not None:
            rec.state(payload)
        self._publish(self._pub_feedback, "feedback", {**state.feedback(), "contact": state.contact})
        shape = state.shape
        if shape is not None and id(shape) != self._last_shape_id and now - self._last_shape_time >= self._shape_period:
            self._last_shape_id = id(shape)
            self._last_shape_time = now
            body: dict[str, Any] = {"points": np.asarray(shape, dtype=float).round(7).tolist(),
                                    "tip": measured.get("tip"), "free_tip_angle": state.free_tip_angle}
            if self.scene:
                body.update(self.scene)
            self._publish(self._pub_shape, "shape", body)
        return state

    def close(self) -> None:
        for q in self._queryables:
            q.undeclare()
        for s in self._subs:
            s.undeclare()
        self._token.undeclare()
        self._session_token.undeclare()
        for p in (self._pub_measured, self._pub_feedback, self._pub_shape, self._pub_event, self._pub_lease):
            p.undeclare()
