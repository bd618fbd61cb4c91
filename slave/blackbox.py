"""The slave's black box: its own MCAP record of what it was told and what it did.

``catheter-slave run --record DIR`` writes ``DIR/<id>-<UTC time>.mcap`` with, under
``catheter/<id>/``:

* ``blackbox/input`` — every ``master/servo``, ``master/command`` and ``slave/lease`` payload
  received, with its verdict (``accepted``) and, when refused, the ``reason``; the payload is kept
  as received (text, cut at :data:`MAX_PAYLOAD_CHARS`), hostile ones included;
* ``slave/measured`` — the published state, every ``decimate``-th tick (1 = loop rate);
* ``slave/event`` — every published event (faults, commands, rejections, lease and clock events);
* ``blackbox/config`` — at start and whenever it changes: the slave configuration, the
  calibration in use and how the slave was started (``notes``: e.g. ``insecure``).

Log times are the slave's wall clock. The loop thread only queues; a writer thread writes and,
every ``flush_period`` s, closes the chunk and syncs it to disk, so a slave killed by SIGKILL or a
power loss loses at most the last ``flush_period`` s plus what the disk had not yet taken.
:func:`read_blackbox` reads the file back, also the truncated file of a killed slave.
"""
from __future__ import annotations

import json
import queue
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

from shared.contract.keys import Keys
from shared.contract.messages import SCHEMAS, schema_json
from shared.mcaplog import McapLog, iter_log

MAX_PAYLOAD_CHARS = 2048
"""Longest received payload kept as is (a hostile 64 kB payload is cut, its length noted)."""
FLUSH_PERIOD_S = 0.5

INPUT_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "catheter.blackbox.input",
    "description": "One message the slave received and its verdict. t: receipt, s on the slave's wall clock.",
    "type": "object",
    "properties": {
        "t": {"type": "number"}, "channel": {"type": "string"}, "accepted": {"type": "boolean"},
        "reason": {"type": ["string", "null"]}, "payload": {"type": "string"},
        "payload_bytes": {"type": "integer", "minimum": 0},
    },
    "required": ["t", "channel", "accepted", "reason", "payload", "payload_bytes"],
}
CONFIG_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "catheter.blackbox.config",
    "description": "The slave's configuration, the calibration in use, and how it was started.",
    "type": "object",
    "properties": {"config": {"type": ["object", "null"]}, "calibration": {"type": ["object", "null"]},
                   "notes": {"type": "object"}},
    "required": ["config", "calibration", "notes"],
}


class BlackBox:
    """Record to a new file in ``directory``. ``clock``: the slave's wall clock (s)."""

    def __init__(self, directory: str | Path, keys: Keys, *, decimate: int = 1,
                 flush_period: float = FLUSH_PERIOD_S, clock: Callable[[], float] = time.time) -> None:
        if int(decimate) != decimate or decimate < 1:
            raise ValueError(f"decimate: a whole number >= 1 expected, got {decimate!r}")
        if not flush_period > 0:
            raise ValueError(f"flush_period: must be > 0 s, got {flush_period!r}")
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        self.path = d / f"{keys.catheter_id}-{stamp}.mcap"
        n = 1
        while self.path.exists():
            self.path, n = d / f"{keys.catheter_id}-{stamp}-{n}.mcap", n + 1
        self.decimate = int(decimate)
        self.flush_period = float(flush_period)
        self.clock = clock
        self.counts: dict[str, int] = defaultdict(int)
        self._log = McapLog(self.path)
        p = keys.prefix
        self._ch = {
            "input": self._log.channel(f"{p}/blackbox/input", INPUT_SCHEMA["title"], json.dumps(INPUT_SCHEMA)),
            "config": self._log.channel(f"{p}/blackbox/config", CONFIG_SCHEMA["title"], json.dumps(CONFIG_SCHEMA)),
            "measured": self._log.channel(f"{p}/slave/measured", SCHEMAS["measured"]["title"], schema_json("measured")),
            "event": self._log.channel(f"{p}/slave/event", SCHEMAS["event"]["title"], schema_json("event")),
        }
        self._ticks = 0
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._run, name="blackbox-writer", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ the loop thread: queue only
    def _put(self, kind: str, t: float, data: Any) -> None:
        self._queue.put((kind, t, data))

    def input(self, channel: str, t_monotonic: float, payload: bytes, accepted: bool, reason: str | None) -> None:
        """A received message and its verdict (``t_monotonic`` is not used: receipt ≈ now)."""
        self._put("input", self.clock(), (channel, bytes(payload[: 4 * MAX_PAYLOAD_CHARS]), len(payload),
                                          bool(accepted), reason))

    def state(self, payload: bytes) -> None:
        """A published ``slave/measured``; every ``decimate``-th is kept."""
        self._ticks += 1
        if (self._ticks - 1) % self.decimate == 0:
            self._put("measured", self.clock(), payload)

    def event(self, payload: bytes) -> None:
        self._put("event", self.clock(), payload)

    def config(self, config: dict | None, calibration: dict | None, notes: dict | None = None) -> None:
        """The configuration and calibration in use (at start and whenever they change)."""
        body = {"config": config, "calibration": calibration, "notes": dict(notes or {})}
        self._put("config", self.clock(), json.dumps(body, allow_nan=False, default=str).encode())

    # ------------------------------------------------------------ the writer thread
    def _write(self, kind: str, t: float, data: Any) -> None:
        t_ns = int(t * 1e9)
        if kind == "input":
            channel, raw, size, accepted, reason = data
            text = raw.decode("utf-8", "backslashreplace")[:MAX_PAYLOAD_CHARS]
            body = {"t": t, "channel": channel, "accepted": accepted, "reason": reason, "payload": text,
                    "payload_bytes": size}
            self._log.add(self._ch["input"], t_ns, json.dumps(body).encode(), sequence=self.counts["input"])
        elif kind == "config":
            self._log.add(self._ch["config"], t_ns, data, sequence=self.counts["config"])
        else:
            self._log.add_wire(self._ch[kind], t_ns, data)
        self.counts[kind] += 1

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_period
        while True:
            timeout = max(next_flush - time.monotonic(), 0.0)
            try:
                self._write(*self._queue.get(timeout=timeout))
                while True:  # drain what is queued before looking at the clock again
                    self._write(*self._queue.get_nowait())
            except queue.Empty:
                pass
            if time.monotonic() >= next_flush:
                self._log.flush(fsync=True)
                next_flush = time.monotonic() + self.flush_period
                if self._closing.is_set() and self._queue.empty():
                    return

    def close(self, metadata: dict[str, str] | None = None) -> None:
        """Write what is queued, the summary and ``metadata`` (the MCAP ``blackbox`` record)."""
        self._closing.set()
        self._thread.join(timeout=5.0 + self.flush_period)
        self._log.close({"blackbox": metadata or {}})


def read_blackbox(path: str | Path) -> dict[str, list[dict]]:
    """Channel (``blackbox/input``, ``slave/measured`` …) → decoded messages in file order, each
    with ``_log_time`` (s); reads the truncated file of a killed slave up to its last flush."""
    out: dict[str, list[dict]] = defaultdict(list)
    for topic, log_time, data in iter_log(path):
        short = topic.split("/", 2)[2] if topic.count("/") >= 2 else topic
        msg = json.loads(data)
        msg["_log_time"] = log_time / 1e9
        out[short].append(msg)
    return dict(out)
