"""Wire messages: JSON with a JSON Schema per message and a schema version.

Every message carries ``v`` (schema version), ``seq`` (int, increasing per sender) and
``stamp`` (s, sender's wall clock, ``time.time()``). SI units throughout (m, rad, N, s).

``encode`` refuses NaN/inf and anything its schema forbids, so a sender cannot emit what a
receiver would reject; ``decode`` is the first half of validation on receipt (parse +
schema); :mod:`shared.contract.validation` adds age and sequence checks.
"""
from __future__ import annotations

import json
import math
from functools import lru_cache
from typing import Any

import jsonschema

from shared.contract.fastschema import compile_schema

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 65536
"""Bigger payloads are rejected before parsing (a hostile sender cannot make us parse megabytes)."""

# Plausible physical ranges on the wire. The slave's safety layer applies the real limits;
# these only reject values no sane master would ever send.
MAX_ANGLE = math.pi            # rad, |free-space tip angle target|
MAX_FORCE = 2.0                # N (~204 gf), force target
MAX_HANDLE = 0.05              # m, handle (knob) displacement target
MAX_SEQ = 2**53                # JSON-safe integer
MAX_LEASE_CHARS = 64           # a lease holder id (the master's random id)
MEASURED_HISTORY = 1000        # slave/measured payloads the slave keeps for slave/measured_history


class Rejected(ValueError):
    """A received message failed validation; ``reason`` is a short machine-readable cause,
    ``seq`` the message's sequence number when it was well formed enough to have one."""

    def __init__(self, reason: str, detail: str = "", seq: int | None = None):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail
        self.seq = seq


_num = {"type": "number"}
_header = {
    "v": {"const": SCHEMA_VERSION},
    "seq": {"type": "integer", "minimum": 0, "maximum": MAX_SEQ},
    "stamp": {"type": "number", "minimum": 0},
}
_header_required = ["v", "seq", "stamp"]


def _schema(title: str, description: str, props: dict, required: list[str], closed: bool) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": {**_header, **props},
        "required": _header_required + required,
        "additionalProperties": not closed,
    }


SERVO = _schema(
    "catheter.master.servo", "Streamed target from the master. value: rad (angle), N (force), m (handle); ignored in hold.",
    {
        "mode": {"enum": ["hold", "angle", "force", "handle"]},
        "value": _num,
        "motion_compensation": {"type": "boolean"},
        "clutch": {"type": "boolean"},
        "lease": {"type": "string", "maxLength": MAX_LEASE_CHARS},
    },
    ["mode", "value", "motion_compensation"], closed=True)
SERVO["allOf"] = [
    {"if": {"properties": {"mode": {"const": "angle"}}},
     "then": {"properties": {"value": {"minimum": -MAX_ANGLE, "maximum": MAX_ANGLE}}}},
    {"if": {"properties": {"mode": {"const": "force"}}},
     "then": {"properties": {"value": {"minimum": 0.0, "maximum": MAX_FORCE}}}},
    {"if": {"properties": {"mode": {"const": "handle"}}},
     "then": {"properties": {"value": {"minimum": -MAX_HANDLE, "maximum": MAX_HANDLE}}}},
]

COMMAND = _schema(
    "catheter.master.command", "Discrete command from the master.",
    {"command": {"enum": ["enable", "disable", "estop", "reset"]},
     "lease": {"type": "string", "maxLength": MAX_LEASE_CHARS}},
    ["command"], closed=True)

_nullable_num = {"type": ["number", "null"]}
_band = {"enum": ["insufficient", "safe", "excessive", None]}
MEASURED = _schema(
    "catheter.slave.measured", "Slave state at loop rate. Lengths m, angles rad, forces N, times s.",
    {
        "mode": {"type": "string"},
        "enabled": {"type": "boolean"},
        "handle": _nullable_num,
        "handle_setpoint": _num,
        "tip": {"type": ["array", "null"], "items": _num, "minItems": 3, "maxItems": 3},
        "force_estimate": _nullable_num,
        "force_measured": _nullable_num,
        "band": _band,
        "contact": {"type": "boolean"},
        "faults": {"type": "array", "items": {"type": "string"}},
        "rejected": {"type": "integer", "minimum": 0},
        "servo_seq": {"type": ["integer", "null"]},
        "servo_dwell": _nullable_num,
        "servo_received": {"type": "integer", "minimum": 0},
        "command_seq": {"type": ["integer", "null"]},
        "tip_age": _nullable_num,
        "force_estimate_sigma": {"type": ["number", "null"], "minimum": 0.0},
        "force_estimate_reason": {"type": ["string", "null"]},
        "force_range": _band,
        "force_range_posteriors": {
            "type": ["object", "null"],
            "properties": {b: {"type": "number", "minimum": 0.0, "maximum": 1.0}
                           for b in ("insufficient", "safe", "excessive")},
            "required": ["insufficient", "safe", "excessive"]},
        "strain_angle": _nullable_num,
    },
    ["mode", "handle", "handle_setpoint", "tip", "force_estimate", "force_measured", "band", "contact",
     "faults", "rejected"], closed=False)

FEEDBACK = _schema(
    "catheter.slave.feedback", "Force feedback for the haptic/console side.",
    {"force": _num, "band": _band, "contact": {"type": "boolean"}},
    ["force", "band"], closed=False)

SHAPE = _schema(
    "catheter.slave.shape", "Catheter centerline in the base frame (m), at camera rate; optional free-space ghost.",
    {
        "points": {"type": "array", "items": {"type": "array", "items": _num, "minItems": 2, "maxItems": 2}},
        "free_points": {"type": ["array", "null"],
                        "items": {"type": "array", "items": _num, "minItems": 2, "maxItems": 2}},
        "tip_length": _nullable_num,
        "tissue": {"type": ["object", "null"]},
    },
    ["points"], closed=False)

EVENT = _schema(
    "catheter.slave.event", "Rejected commands and faults, with the reason.",
    {"kind": {"type": "string"}, "reason": {"type": "string"}},
    ["kind", "reason"], closed=False)

LEASE_REQUEST = _schema(
    "catheter.master.lease_request",
    "Request on master/lease: acquire or renew (op 'acquire') or give back (op 'release') the "
    "right to command. t0: the master's clock when sent (s); offset, rtt: the master's estimate of "
    "its clock minus the slave's and of the link's round trip (s), from earlier replies.",
    {"op": {"enum": ["acquire", "release"]},
     "holder": {"type": "string", "minLength": 8, "maxLength": MAX_LEASE_CHARS},
     "name": {"type": "string", "maxLength": 128},
     "t0": _num, "offset": _nullable_num, "rtt": _nullable_num},
    ["op", "holder"], closed=True)

LEASE_REPLY = _schema(
    "catheter.slave.lease_reply",
    "Reply on slave/lease to the request of holder. granted: it may command until the lease expires "
    "(ttl s after this reply unless renewed); else holder_name says who commands. t0: echoed; t1: "
    "the slave's clock when it answered (s).",
    {"granted": {"type": "boolean"}, "ttl": _num, "holder_name": {"type": ["string", "null"]},
     "holder": {"type": "string"},
     "expires_in": _nullable_num, "reason": {"type": ["string", "null"]}, "t0": _nullable_num, "t1": _num},
    ["granted", "ttl", "holder", "t1"], closed=False)

SCHEMAS: dict[str, dict] = {
    "servo": SERVO, "command": COMMAND, "measured": MEASURED,
    "feedback": FEEDBACK, "shape": SHAPE, "event": EVENT,
    "lease_request": LEASE_REQUEST, "lease_reply": LEASE_REPLY,
}
"""Message name → JSON Schema (draft 2020-12)."""


@lru_cache(maxsize=None)
def _validator(name: str) -> jsonschema.protocols.Validator:
    schema = SCHEMAS[name]
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def _no_constants(token: str) -> float:
    raise Rejected("non_finite", f"{token} in JSON")


def _finite(obj: Any, depth: int = 0) -> None:
    """Reject inf/NaN that slipped through as huge literals (1e999 parses to inf)."""
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise Rejected("non_finite", "number overflows to inf")
    elif isinstance(obj, dict):
        for v in obj.values():
            _finite(v, depth + 1)
    elif isinstance(obj, list):
        for v in obj:
            _finite(v, depth + 1)


def _is_int(v: Any) -> bool:
    return (isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, float) and v.is_integer())


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


_SERVO_KEYS = frozenset(SERVO["properties"])
_COMMAND_KEYS = frozenset(COMMAND["properties"])
_HAND_CHECKED = frozenset({"servo", "command"})
_SERVO_RANGE = {"angle": (-MAX_ANGLE, MAX_ANGLE), "force": (0.0, MAX_FORCE), "handle": (-MAX_HANDLE, MAX_HANDLE)}


def _hand_check(name: str, msg: dict) -> str | None:
    """The servo/command schemas as hand-written code (≈ 5 µs a message: the slave checks every
    incoming one at loop rate, hostile floods included; the compiled check takes ≈ 15 µs)."""
    keys = _SERVO_KEYS if name == "servo" else _COMMAND_KEYS
    extra = msg.keys() - keys
    if extra:
        return f"unexpected field {sorted(extra)[0]!r}"
    for k in ("v", "seq", "stamp", *(("mode", "value", "motion_compensation") if name == "servo" else ("command",))):
        if k not in msg:
            return f"{k!r} is a required property"
    if not (_is_int(msg["v"]) and msg["v"] == SCHEMA_VERSION):
        return "v: wrong schema version"
    if not (_is_int(msg["seq"]) and 0 <= msg["seq"] <= MAX_SEQ):
        return "seq: not an integer in range"
    if not (_is_num(msg["stamp"]) and msg["stamp"] >= 0):
        return "stamp: not a number >= 0"
    if name == "command":
        if "lease" in msg and not (isinstance(msg["lease"], str) and len(msg["lease"]) <= MAX_LEASE_CHARS):
            return f"lease: not a string of at most {MAX_LEASE_CHARS} characters"
        return None if msg["command"] in COMMAND["properties"]["command"]["enum"] else "command: not one of the commands"
    mode, value = msg["mode"], msg["value"]
    if mode not in SERVO["properties"]["mode"]["enum"]:
        return "mode: not one of the modes"
    if not _is_num(value):
        return "value: not a number"
    if not isinstance(msg["motion_compensation"], bool):
        return "motion_compensation: not a boolean"
    if "clutch" in msg and not isinstance(msg["clutch"], bool):
        return "clutch: not a boolean"
    if "lease" in msg and not (isinstance(msg["lease"], str) and len(msg["lease"]) <= MAX_LEASE_CHARS):
        return f"lease: not a string of at most {MAX_LEASE_CHARS} characters"
    lo_hi = _SERVO_RANGE.get(mode)
    if lo_hi is not None and not lo_hi[0] <= value <= lo_hi[1]:
        return f"value: {value} outside [{lo_hi[0]}, {lo_hi[1]}] for {mode}"
    return None


_COMPILED = {name: compile_schema(schema) for name, schema in SCHEMAS.items()}


def _fast_check(name: str, msg: dict) -> str | None:
    """The message's JSON Schema as plain code: hand-written for the master's messages, compiled
    (``shared.contract.fastschema``) for the slave's — 5-15× faster than the generic validator,
    as every message is checked on receipt at loop rate. Returns the first problem or None;
    tests assert both agree with ``jsonschema`` on valid and invalid messages."""
    return _hand_check(name, msg) if name in _HAND_CHECKED else _COMPILED[name](msg)


MAX_NESTING = {"servo": 4, "command": 4}
"""Most ``[``/``{`` a master message may hold: refuse deep nesting before parsing it."""


def encode(name: str, msg: dict, validate: bool = True) -> bytes:
    """Message dict → JSON bytes; ValueError if it holds NaN/inf or (``validate``) breaks its
    schema. The slave's loop-rate messages skip the schema check on the hot path (tests check
    what it publishes against the schemas); JSON's NaN/inf ban always holds."""
    if name not in SCHEMAS:
        raise ValueError(f"name: unknown message {name!r}")
    try:
        text = json.dumps(msg, allow_nan=False, separators=(",", ":"))
    except ValueError as exc:
        raise ValueError(f"msg: {name} holds NaN/inf ({exc})") from None
    if validate or name in MAX_NESTING:  # what the master sends is always checked
        problem = _fast_check(name, msg)
        if problem is not None:
            raise ValueError(f"msg: {name} breaks its schema: {problem}")
    return text.encode()


def decode(name: str, payload: bytes | bytearray | memoryview | str) -> dict:
    """JSON bytes → message dict, checked against its schema; raises :class:`Rejected`."""
    if name not in SCHEMAS:
        raise ValueError(f"name: unknown message {name!r}")
    if isinstance(payload, str):
        payload = payload.encode("utf-8", "surrogatepass")
    payload = bytes(payload)
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise Rejected("too_large", f"{len(payload)} bytes")
    nest = MAX_NESTING.get(name)
    if nest is not None and payload.count(b"[") + payload.count(b"{") > nest:
        raise Rejected("malformed", "too many nested values")
    try:
        msg = json.loads(payload.decode("utf-8"), parse_constant=_no_constants)
    except Rejected:
        raise
    except UnicodeDecodeError:
        raise Rejected("bad_encoding", "not UTF-8") from None
    except RecursionError:
        raise Rejected("malformed", "nesting too deep") from None
    except ValueError as exc:
        raise Rejected("malformed", str(exc)[:80]) from None
    if not isinstance(msg, dict):
        raise Rejected("schema", "not a JSON object")
    try:
        _finite(msg)
    except RecursionError:
        raise Rejected("malformed", "nesting too deep") from None
    if isinstance(msg.get("v"), int) and not isinstance(msg.get("v"), bool) and msg["v"] != SCHEMA_VERSION:
        raise Rejected("version", f"v={msg['v']}, expected {SCHEMA_VERSION}")
    problem = _fast_check(name, msg)
    if problem is not None:
        raise Rejected("schema", problem[:120])
    return msg


def schema_json(name: str) -> str:
    """The JSON Schema text of a message (for MCAP channels and docs)."""
    return json.dumps(SCHEMAS[name], sort_keys=True)
