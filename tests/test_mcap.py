"""MCAP session logs: a 60 s session at 500 Hz (written faster than real time) reads back with
the mcap library, every channel with its JSON Schema, no message lost (sequence check)."""
import json
import math
import threading

import jsonschema
from mcap.reader import make_reader

from master.report import sequence_check
from master.session_log import SessionLog, read_session, session_summary
from shared.contract.keys import Keys
from shared.contract.messages import SCHEMAS

RATE, SECONDS = 500, 60


def bodies(t: float, k: int) -> dict:
    return {
        "master/servo": {"mode": "force", "value": 0.196, "motion_compensation": True},
        "slave/measured": {"mode": "force", "enabled": True, "handle": 0.012 + 1e-4 * math.sin(t), "handle_setpoint": 0.012,
                           "tip": [0.07, 0.02, 0.6], "force_estimate": 0.19, "force_measured": 0.2, "band": "safe",
                           "contact": True, "faults": [], "rejected": 0, "servo_seq": k, "servo_dwell": 0.001},
        "slave/feedback": {"force": 0.2, "band": "safe"},
    }


def test_a_60s_500hz_session_reads_back_complete_with_schemas(tmp_path):
    path = tmp_path / "session.mcap"
    keys = Keys()
    seq = {}
    sent = {}
    with SessionLog(path, keys, metadata={"phases": "[]"}) as log:
        def writer(channels):  # Zenoh delivers from several threads: record concurrently
            for k in range(RATE * SECONDS):
                t = k / RATE
                b = bodies(t, k)
                for ch in channels:
                    msg = {"v": 1, "seq": k, "stamp": 1.8e9 + t, **b[ch]}
                    log.record(ch, int((1.8e9 + t) * 1e9), json.dumps(msg).encode())
                    sent[ch] = sent.get(ch, 0) + 1
        threads = [threading.Thread(target=writer, args=(chs,)) for chs in (["master/servo"], ["slave/measured", "slave/feedback"])]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        for k in range(SECONDS * 30):  # shape at camera rate
            log.record("slave/shape", int((1.8e9 + k / 30) * 1e9),
                       json.dumps({"v": 1, "seq": k, "stamp": 1.8e9 + k / 30, "points": [[0, 0], [0.01, 0.001]]}).encode())
        for k, c in enumerate(("enable", "disable")):
            log.record("master/command", int(1.8e18) + k, json.dumps({"v": 1, "seq": k, "stamp": 1.8e9, "command": c}).encode())
        log.record("slave/event", int(1.8e18), json.dumps({"v": 1, "seq": 0, "stamp": 1.8e9, "kind": "command", "reason": "enabled"}).encode())
    # the mcap library reads it: every channel has its JSON Schema, counts match
    summary = session_summary(path)
    assert summary["message_count"] == RATE * SECONDS * 3 + SECONDS * 30 + 3
    by_topic = summary["channels"]
    for ch, name in (("master/servo", "servo"), ("master/command", "command"), ("slave/measured", "measured"),
                     ("slave/feedback", "feedback"), ("slave/shape", "shape"), ("slave/event", "event")):
        info = by_topic[f"catheter/cath0/{ch}"]
        assert info["schema"] == SCHEMAS[name]["title"] and info["schema_encoding"] == "jsonschema"
    with open(path, "rb") as f:
        reader = make_reader(f)
        schemas = {s.id: json.loads(s.data) for s in reader.get_summary().schemas.values()}
        for sid, schema in schemas.items():
            jsonschema.Draft202012Validator.check_schema(schema)
        checked = 0
        for schema, channel, message in reader.iter_messages():
            if message.sequence % 997 == 0:  # a sample of every channel validates against its own schema
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
                checked += 1
        assert checked > 90
    # no message lost: the wire sequence numbers have no gap on any channel
    msgs = read_session(path)
    for ch in ("master/servo", "slave/measured", "slave/feedback"):
        check = sequence_check(msgs[ch])
        assert check == {"messages": RATE * SECONDS, "missing": 0, "out_of_order": 0}, ch
    assert sequence_check(msgs["slave/shape"])["missing"] == 0


def test_log_path_must_be_mcap(tmp_path):
    import pytest
    with pytest.raises(ValueError, match="path"):
        SessionLog(tmp_path / "x.json", Keys())
