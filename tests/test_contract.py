"""Wire contract: schemas, encoding, validation on receipt (types, NaN/inf, ranges, age, sequence)."""
import json
import math

import jsonschema
import pytest

from shared.contract.keys import Keys
from shared.contract.messages import SCHEMAS, Rejected, decode, encode
from shared.contract.targets import CommandKind, Mode
from shared.contract.validation import InboundValidator, Sequencer

NOW = 1_800_000_000.0


def servo(**kw):
    msg = {"v": 1, "seq": 5, "stamp": NOW - 0.01, "mode": "force", "value": 0.2, "motion_compensation": True}
    msg.update(kw)
    return json.dumps(msg).encode()


def validator(**kw):
    return InboundValidator(clock=lambda: NOW, **kw)


def test_every_schema_is_valid_draft_2020_12():
    for name, schema in SCHEMAS.items():
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema["title"].startswith("catheter."), name


def test_valid_servo_becomes_a_typed_target():
    t = validator().servo(servo())
    assert t.mode is Mode.FORCE and t.value == 0.2 and t.motion_compensation and t.seq == 5


def test_valid_command_becomes_a_typed_command():
    c = validator().command(json.dumps({"v": 1, "seq": 1, "stamp": NOW, "command": "estop"}).encode())
    assert c.command is CommandKind.ESTOP


@pytest.mark.parametrize("payload, reason", [
    (b"\xff\xfe", "bad_encoding"),
    (b"{not json", "malformed"),
    (b"[1, 2]", "schema"),
    (b'{"v":1,"seq":1,"stamp":1.8e9,"mode":"force","value":NaN,"motion_compensation":true}', "non_finite"),
    (b'{"v":1,"seq":1,"stamp":1.8e9,"mode":"force","value":Infinity,"motion_compensation":true}', "non_finite"),
    (b'{"v":1,"seq":1,"stamp":1.8e9,"mode":"force","value":1e999,"motion_compensation":true}', "non_finite"),
    (b"[" * 100000 + b"]" * 100000, "too_large"),
    (b'{"a":' * 5000 + b"1" + b"}" * 5000, "malformed"),
])
def test_malformed_payloads_are_rejected_with_a_reason(payload, reason):
    with pytest.raises(Rejected) as exc:
        validator().servo(payload)
    assert exc.value.reason == reason


@pytest.mark.parametrize("change", [
    {"mode": "warp"}, {"value": "0.2"}, {"value": True}, {"motion_compensation": 1},
    {"seq": -1}, {"seq": 1.5}, {"v": 2}, {"stamp": "now"}, {"extra": 1},
    {"mode": "force", "value": -0.1}, {"mode": "force", "value": 5.0},
    {"mode": "angle", "value": 4.0}, {"mode": "handle", "value": 1.0},
])
def test_wrong_types_and_out_of_range_values_are_rejected(change):
    with pytest.raises(Rejected):
        validator().servo(servo(**change))


def test_missing_field_is_rejected():
    msg = json.loads(servo())
    del msg["motion_compensation"]
    with pytest.raises(Rejected):
        validator().servo(json.dumps(msg).encode())


def test_stale_and_future_stamps_are_rejected():
    v = validator(max_age=0.1, max_future=0.05)
    with pytest.raises(Rejected) as exc:
        v.servo(servo(stamp=NOW - 0.2))
    assert exc.value.reason == "stale"
    with pytest.raises(Rejected) as exc:
        v.servo(servo(stamp=NOW + 0.2))
    assert exc.value.reason == "future"
    assert v.servo(servo(stamp=NOW - 0.09)).seq == 5


def test_out_of_order_and_repeated_sequence_numbers_are_rejected():
    v = validator()
    v.servo(servo(seq=10))
    for seq in (10, 9, 0):
        with pytest.raises(Rejected) as exc:
            v.servo(servo(seq=seq))
        assert exc.value.reason == "out_of_order"
    assert v.servo(servo(seq=11)).seq == 11


def test_a_rejected_message_does_not_advance_the_sequence():
    v = validator()
    with pytest.raises(Rejected):
        v.servo(servo(seq=1000, value=float("nan")) .replace(b"NaN", b"NaN"))
    assert v.servo(servo(seq=1)).seq == 1


def test_servo_and_command_sequences_are_independent():
    v = validator()
    v.servo(servo(seq=100))
    assert v.command(json.dumps({"v": 1, "seq": 1, "stamp": NOW, "command": "enable"}).encode()).seq == 1


def test_encode_refuses_what_a_receiver_would_reject():
    with pytest.raises(ValueError, match="NaN"):
        encode("servo", json.loads(servo()) | {"value": math.nan})
    with pytest.raises(ValueError, match="schema"):
        encode("servo", json.loads(servo()) | {"mode": "warp"})
    assert decode("servo", encode("servo", json.loads(servo())))["value"] == 0.2


def test_sequencer_stamps_version_increasing_seq_and_time():
    s = Sequencer(clock=lambda: 42.0, start=7)
    a, b = s.stamp("servo", {"x": 1}), s.stamp("servo", {"x": 2})
    assert (a["v"], a["seq"], a["stamp"], b["seq"]) == (1, 7, 42.0, 8)


def test_keys_live_under_catheter_id():
    k = Keys("bench2")
    assert k.servo == "catheter/bench2/master/servo"
    assert k.alive_master == "catheter/bench2/alive/master"
    assert k.channel(k.measured) == "slave/measured"
    with pytest.raises(ValueError, match="catheter_id"):
        Keys("a/b")


def test_fast_servo_and_command_checks_agree_with_the_json_schemas():
    """The slave's hot-path checks are the schemas as code: same verdict on 4000 messages."""
    import random
    from shared.contract.messages import _fast_check, _validator
    rng = random.Random(7)
    pool = {"v": [1, 2, 1.0, True, "1"], "seq": [0, 5, -1, 2**53 + 1, 3.0, 3.5, False, None],
            "stamp": [0, NOW, -1.0, "x", True], "mode": ["hold", "angle", "force", "handle", "warp", 1],
            "value": [0.0, -0.1, 0.5, 2.5, 3.5, -3.5, 0.04, 0.06, "1", True, None],
            "motion_compensation": [True, False, 0, "yes"], "clutch": [True, 1],
            "command": ["enable", "disable", "estop", "reset", "boom", 3], "extra": [1]}
    agree = 0
    for name, fields in (("servo", ("v", "seq", "stamp", "mode", "value", "motion_compensation", "clutch", "extra")),
                         ("command", ("v", "seq", "stamp", "command", "extra"))):
        for _ in range(2000):
            msg = {k: rng.choice(pool[k]) for k in fields if rng.random() < (0.15 if k in ("extra", "clutch") else 0.93)}
            assert (_fast_check(name, msg) is None) == _validator(name).is_valid(msg), msg
            agree += 1
    assert agree == 4000


def test_compiled_checks_of_the_slave_messages_agree_with_the_json_schemas():
    """Every slave → master message is checked on receipt by its compiled schema
    (shared.contract.fastschema): same verdict as jsonschema on valid and mutated messages."""
    import random
    from shared.contract.messages import _fast_check, _validator
    rng = random.Random(11)
    good = {
        "measured": {"v": 1, "seq": 3, "stamp": NOW, "mode": "force", "enabled": True, "handle": 0.015,
                     "handle_setpoint": 0.0151, "tip": [0.05, 0.02, 0.7], "force_estimate": 0.19,
                     "force_measured": None, "band": "safe", "contact": True, "faults": ["watchdog"],
                     "rejected": 0, "servo_seq": 7, "servo_dwell": 0.001, "servo_received": 9, "tip_age": 0.04},
        "feedback": {"v": 1, "seq": 3, "stamp": NOW, "force": 0.2, "band": "insufficient", "contact": False},
        "shape": {"v": 1, "seq": 3, "stamp": NOW, "points": [[0.0, 0.0], [0.01, 0.001]], "free_points": None,
                  "tip_length": 0.015, "tissue": {"point": [0.07, 0.02]}},
        "event": {"v": 1, "seq": 3, "stamp": NOW, "kind": "fault", "reason": "watchdog"},
    }
    odd = [None, True, 0, -1, 2.5, 2**53 + 1, "x", "safe", [], [1.0, 2.0], [[0.0, 1.0]], [[0.0]], [0.1, 0.2, 0.3],
           {}, ["a"], [1, "b"], 1.0]
    n = 0
    for name, msg in good.items():
        assert _fast_check(name, msg) is None and _validator(name).is_valid(msg)
        for _ in range(1500):
            m = dict(msg)
            for key in rng.sample(sorted(m), rng.randint(1, 3)):
                if rng.random() < 0.15:
                    del m[key]
                else:
                    m[key] = rng.choice(odd)
            if rng.random() < 0.1:
                m["extra"] = 1
            assert (_fast_check(name, m) is None) == _validator(name).is_valid(m), (name, m)
            n += 1
    assert n == 6000


def test_schema_compiler_refuses_keywords_it_does_not_implement():
    from shared.contract.fastschema import compile_schema
    with pytest.raises(ValueError, match="pattern"):
        compile_schema({"type": "object", "properties": {"a": {"type": "string", "pattern": "^x"}}})
