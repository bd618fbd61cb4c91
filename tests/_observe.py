"""A passive observer for the network tests: ``python -m tests._observe OUT.jsonl --connect EP
[transport flags]`` subscribes ``slave/measured`` and appends one JSON line per message
(receipt ``t`` and the slave's ``stamp``, wall clock; mode, enabled, faults, forces) until
SIGTERM or ``--duration``. It publishes nothing."""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

from shared.contract.keys import Keys
from shared.contract.transport import add_transport_args, open_session, options_from_args

def read_rows(path) -> list[dict]:
    """The observer's rows so far. A line the observer is still writing (no newline yet) is left
    for the next read: the file is read while it grows."""
    text = open(path).read()
    complete = text[:text.rfind("\n") + 1]
    return [json.loads(line) for line in complete.splitlines() if line.strip()]


FIELDS = ("stamp", "seq", "mode", "enabled", "faults", "force_measured", "master_alive", "handle", "rejected", "servo_received")


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("out")
    p.add_argument("--duration", type=float, default=120.0)
    add_transport_args(p)
    a = p.parse_args(argv)
    session = open_session(options_from_args(a))
    out = open(a.out, "a", buffering=1)
    lock = threading.Lock()

    def on(sample):
        try:
            m = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        line = json.dumps({"t": time.time(), **{k: m.get(k) for k in FIELDS}})
        with lock:
            out.write(line + "\n")
    sub = session.declare_subscriber(Keys(a.id).measured, on)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print(json.dumps({"ready": True}), flush=True)
    done.wait(a.duration)
    sub.undeclare()
    session.close()
    out.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
