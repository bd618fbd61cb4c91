"""MCAP session logs: every channel of the wire contract with its JSON Schema (opens in Foxglove).

One MCAP channel per key (topic = the Zenoh key expression), schema encoding ``jsonschema``,
message encoding ``json``; ``log_time`` is the master's receipt (or send) time, ``publish_time``
the sender's ``stamp``, and the MCAP ``sequence`` the message's wire ``seq``. Writing is
thread-safe (Zenoh delivers from its own threads). :func:`read_session` loads a log back.
"""
from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

from mcap.reader import make_reader

from shared.contract.keys import CHANNEL_MESSAGE, Keys
from shared.contract.messages import SCHEMAS, schema_json
from shared.mcaplog import McapLog


LOG_ONLY_CHANNELS = {"master/event": "event"}
"""Channels the master writes to its log only: channel → schema (``master/event``: the master's
events, e.g. ``inbound_rejected`` with ``key``, ``reason``, ``count``)."""


class SessionLog:
    """Record messages to ``path``; use as a context manager or call ``close``."""

    def __init__(self, path: str | Path, keys: Keys, metadata: dict[str, str] | None = None) -> None:
        if Path(path).suffix != ".mcap":
            raise ValueError(f"path: a session log ends in .mcap, got {str(path)!r}")
        self.path = Path(path)
        self.keys = keys
        self._log = McapLog(self.path)
        self._channels = {channel: self._log.channel(f"{keys.prefix}/{channel}", SCHEMAS[name]["title"],
                                                     schema_json(name))
                          for channel, name in CHANNEL_MESSAGE.items()}
        self.counts: dict[str, int] = defaultdict(int)
        # the master's own events (rejected slave/* messages …): in the log, never on the wire
        for channel, name in LOG_ONLY_CHANNELS.items():
            self._channels[channel] = self._log.channel(f"{keys.prefix}/{channel}", "catheter.master.event",
                                                        schema_json(name))
        self.metadata: dict[str, str] = {str(k): str(v) for k, v in (metadata or {}).items()}
        """Written as the MCAP ``session`` metadata record on close (add to it while recording)."""

    def record(self, channel: str, log_time_ns: int, payload: bytes) -> None:
        """Add one message (``channel`` like ``slave/measured``); unknown channels are ignored."""
        cid = self._channels.get(channel)
        if cid is not None and self._log.add_wire(cid, log_time_ns, payload):
            self.counts[channel] += 1

    def close(self) -> None:
        self._log.close({"session": self.metadata})

    def __enter__(self) -> "SessionLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_session(path: str | Path) -> dict[str, list[dict]]:
    """Channel (``slave/measured`` …) → decoded messages in log order, each with ``_log_time`` (s)."""
    out: dict[str, list[dict]] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            short = channel.topic.split("/", 2)[2] if channel.topic.count("/") >= 3 else channel.topic
            msg = json.loads(message.data)
            msg["_log_time"] = message.log_time / 1e9
            out[short].append(msg)
    return dict(out)


def session_summary(path: str | Path) -> dict:
    """Channels with their schema names and message counts (from the MCAP summary section)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        raise ValueError(f"path: {path} has no MCAP summary (not closed?)")
    stats = summary.statistics
    channels = {}
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        channels[ch.topic] = {"schema": schema.name if schema else None,
                              "schema_encoding": schema.encoding if schema else None,
                              "messages": stats.channel_message_counts.get(cid, 0) if stats else None}
    return {"channels": channels, "message_count": stats.message_count if stats else None}
