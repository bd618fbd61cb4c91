"""MCAP logs of JSON messages, for the master's session log and the slave's black box.

One MCAP channel per topic with its JSON Schema (schema encoding ``jsonschema``, message encoding
``json``: the files open in Foxglove). :meth:`McapLog.add_wire` takes a wire message as sent or
received: the MCAP ``sequence`` is its ``seq`` and ``publish_time`` its ``stamp``. Writing is
thread-safe.

Messages are written in zstd chunks. :meth:`McapLog.flush` closes the chunk in progress and hands
it to the operating system (``fsync=True``: to the disk), so a process killed afterwards leaves
a file that holds everything up to that flush, without the summary section a clean ``close``
adds. :func:`iter_log` reads such a file up to its last complete record.
"""
from __future__ import annotations

import json
import os
import struct
import threading
from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

LIBRARY = "catheter-teleop"


class McapLog:
    """An MCAP file being written; use as a context manager or call ``close``."""

    def __init__(self, path: str | Path, chunk_size: int = 1 << 20) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise ValueError(f"path: an MCAP log ends in .mcap, got {str(path)!r}")
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=LIBRARY)
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._closed = False

    def channel(self, topic: str, schema_title: str, schema_text: str) -> int:
        """Register ``topic`` with its JSON Schema (registered once per title); the channel id."""
        with self._lock:
            sid = self._schemas.get(schema_title)
            if sid is None:
                sid = self._writer.register_schema(name=schema_title, encoding="jsonschema",
                                                   data=schema_text.encode())
                self._schemas[schema_title] = sid
            return self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)

    def add(self, channel_id: int, log_time_ns: int, payload: bytes, publish_time_ns: int | None = None,
            sequence: int = 0) -> bool:
        """Write one message; False when the log is already closed."""
        with self._lock:
            if self._closed:
                return False
            self._writer.add_message(channel_id=channel_id, log_time=max(int(log_time_ns), 0), data=payload,
                                     publish_time=max(int(publish_time_ns if publish_time_ns is not None
                                                          else log_time_ns), 0),
                                     sequence=int(sequence) & 0xFFFFFFFF)
            return True

    def add_wire(self, channel_id: int, log_time_ns: int, payload: bytes) -> bool:
        """Write a wire message: its ``seq`` and ``stamp`` (s) become the MCAP sequence and publish time."""
        try:
            head = json.loads(payload)
            seq = int(head.get("seq", 0))
            pub = int(float(head.get("stamp", 0.0)) * 1e9)
        except (ValueError, TypeError, AttributeError, OverflowError):
            seq, pub = 0, log_time_ns
        return self.add(channel_id, log_time_ns, payload, pub, seq)

    def add_metadata(self, name: str, data: dict) -> None:
        with self._lock:
            if not self._closed:
                self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def flush(self, fsync: bool = False) -> None:
        """Close the chunk in progress and write it out (``fsync``: and to the disk)."""
        with self._lock:
            if self._closed:
                return
            self._writer.flush()
            if fsync:
                os.fsync(self._file.fileno())

    def close(self, metadata: dict[str, dict] | None = None) -> None:
        """Write ``metadata`` records (name → {key: value}), the summary, and close the file."""
        with self._lock:
            if self._closed:
                return
            for name, data in (metadata or {}).items():
                if data:
                    self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
            self._closed = True
            self._writer.finish()
            self._file.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> "McapLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def iter_log(path: str | Path) -> Iterator[tuple[str, int, bytes]]:
    """``(topic, log_time_ns, payload)`` in file order, from a closed log or one whose writer was
    killed: reading stops at the first incomplete record (the unflushed tail)."""
    with open(path, "rb") as f:
        it = NonSeekingReader(f).iter_messages(log_time_order=False)
        while True:
            try:
                _schema, channel, message = next(it)
            except StopIteration:
                return
            except (McapError, struct.error, EOFError):
                return  # the truncated tail of a killed writer's file
            yield channel.topic, message.log_time, message.data
