"""The slave's Zenoh endpoint around :class:`slave.core.SlaveCore`.

Subscribes ``master/servo`` and ``master/command``; every payload is validated on receipt
(:class:`shared.contract.validation.InboundValidator`) in Zenoh's callback thread, and only
the typed result is queued for the loop thread. ``tick(now)`` (called by the fixed-rate
loop) hands queued targets/commands/rejections to the core, runs one core tick and publishes
``slave/measured``, ``slave/feedback`` (real-time priority, express), ``slave/shape`` (at
camera rate) and ``slave/event``. It declares ``alive/slave`` and watches ``alive/master``:
when the master's token goes away the core is told (safe hold). Queryables answer
``slave/config`` and ``slave/calibration``.

Every publisher drops under congestion instead of blocking: a cut link must never stall the
control loop (the watchdog has to fire on time).
"""
from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from shared.contract.keys import Keys
from shared.contract.messages import Rejected, encode
from shared.contract.validation import InboundValidator, Sequencer

MAX_INBOX_PER_TICK = 500
"""Queued inputs handed to the core per tick; the rest wait (bounded work per tick)."""
MAX_EVENTS_PER_TICK = 200
"""Events published per tick; the rest wait in a bounded backlog."""
EVENT_BACKLOG = 50_000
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


class SlaveEndpoint:
    """Zenoh side of the slave. ``session``: an open ``zenoh.Session``; ``core``: a SlaveCore.

    ``scene``: static facts for the viewer sent with each shape (``tip_length`` m, ``tissue``
    {"point": [x, y], "normal": [nx, ny]} m), or None. ``clock``: the core's clock (monotonic).
    """

    def __init__(self, session, core, keys: Keys, *, validator: InboundValidator | None = None,
                 scene: dict | None = None, shape_rate_hz: float = 30.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        import zenoh

        self._zenoh = zenoh
        self.session = session
        self.core = core
        self.keys = keys
        self.validator = validator or InboundValidator(max_age=core.config.limits.watchdog_timeout)
        self.scene = scene
        self.clock = clock
        self._seq = Sequencer()
        self._inbox: deque[tuple] = deque()
        self._events: deque[dict] = deque(maxlen=EVENT_BACKLOG)
        self._lock = threading.Lock()  # validator state is touched by Zenoh's callback threads
        self._shape_period = 1.0 / shape_rate_hz
        self._last_shape_time = -1e9
        self._last_shape_id: int | None = None
        self.servo_received = 0
        self.inputs_rejected = 0
        self._last_servo: tuple[int, float] | None = None  # (seq, receipt time on clock)
        self.master_alive = False
        self._notices: list[dict] = []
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
        ]
        self._token = session.liveliness().declare_token(keys.alive_slave)
        # which session speaks for the catheter: masters drop slave/* from any other (master.inbound)
        self._session_token = session.liveliness().declare_token(keys.alive_slave_session(str(session.zid())))
        self._source_sn: dict[int, int] = {}
        self._source_ids: dict[int, Any] = {}

    # ------------------------------------------------------------ Zenoh callbacks (other threads)
    def _on_servo(self, sample) -> None:
        now = self.clock()
        try:
            with self._lock:
                target = self.validator.servo(sample.payload.to_bytes())
        except Rejected as exc:
            self._inbox.append(("rejected", f"master/servo {exc}"))
            return
        except Exception as exc:  # anything unforeseen in a hostile payload is a rejection too
            self._inbox.append(("rejected", f"master/servo internal: {type(exc).__name__}"))
            return
        self._inbox.append(("target", target, now))

    def _on_command(self, sample) -> None:
        try:
            with self._lock:
                cmd = self.validator.command(sample.payload.to_bytes())
        except Rejected as exc:
            self._inbox.append(("rejected", f"master/command {exc}"))
            return
        except Exception as exc:
            self._inbox.append(("rejected", f"master/command internal: {type(exc).__name__}"))
            return
        self._inbox.append(("command", cmd))

    def _on_master_alive(self, sample) -> None:
        import zenoh
        if sample.kind == zenoh.SampleKind.DELETE:
            self._inbox.append(("master_lost",))
        else:
            self._inbox.append(("master_seen",))

    def add_notice(self, event: dict) -> None:
        """A standing ``slave/event`` (``kind``, ``reason``): published now and again whenever a
        master appears, so a console that attaches later still learns it (e.g. ``insecure``)."""
        self._notices.append(dict(event))
        self._events.append(dict(event))

    def _reply_json(self, query, key: str, body: Any) -> None:
        try:
            payload = json.dumps(_clean(json.loads(json.dumps(body, default=_jsonable))), allow_nan=False)
            query.reply(key, payload)
        except Exception as exc:
            query.reply_err(f"{type(exc).__name__}: {exc}")

    def _on_config_query(self, query) -> None:
        self._reply_json(query, self.keys.config, self.core.config.to_dict())

    def _on_calibration_query(self, query) -> None:
        cal = self.core.calibration
        body = cal if cal is None or isinstance(cal, dict) else _jsonable(cal)
        self._reply_json(query, self.keys.calibration, {"calibration": body})

    # ------------------------------------------------------------ loop thread
    def _drain_inbox(self, now: float) -> None:
        core = self.core
        for _ in range(min(len(self._inbox), MAX_INBOX_PER_TICK)):
            item = self._inbox.popleft()
            kind = item[0]
            if kind == "target":
                self.servo_received += 1
                if core.submit_target(item[1], now):
                    self._last_servo = (item[1].seq, item[2])
            elif kind == "command":
                core.submit_command(item[1], now)
            elif kind == "rejected":
                self.inputs_rejected += 1
                core.note_rejected(item[1], now)
            elif kind == "master_lost":
                self.master_alive = False
                core.master_lost(now)
            elif kind == "master_seen":
                self.master_alive = True
                self._events.extend(dict(n) for n in self._notices)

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

    def _publish(self, pub, name: str, body: dict) -> None:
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

    def tick(self, now: float):
        """One loop iteration: inputs → core.tick → publish. Returns the core's state."""
        self._drain_inbox(now)
        state = self.core.tick(now)
        self._queue_events(self.core.drain_events())
        for _ in range(min(len(self._events), MAX_EVENTS_PER_TICK)):
            self._publish(self._pub_event, "event", self._events.popleft())
        measured = state.measured()
        if self._last_servo is not None:
            measured["servo_seq"] = self._last_servo[0]
            measured["servo_dwell"] = self.clock() - self._last_servo[1]
        # the force estimate and the tip belong to a camera frame taken this long ago (s): lets
        # a client compare the estimate with a reference at the right time on any clock
        measured["tip_age"] = now - state.tip_stamp if state.tip_stamp is not None else None
        measured["servo_received"] = self.servo_received
        measured["master_alive"] = self.master_alive
        self._publish(self._pub_measured, "measured", measured)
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
        for p in (self._pub_measured, self._pub_feedback, self._pub_shape, self._pub_event):
            p.undeclare()
