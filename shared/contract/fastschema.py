"""JSON Schemas compiled to plain Python checks, for validation on receipt at loop rate.

``jsonschema``'s generic validator costs ~0.15 ms for a ``slave/measured`` message and
~1.6 ms for a ``slave/shape``; at 500 Hz on the master that is a large share of a core and,
worse, it holds the GIL in Zenoh's callback thread while the next message waits. The wire
schemas use a small subset of JSON Schema (2020-12), so :func:`compile_schema` turns each
into nested closures once. It raises ValueError on a keyword it does not implement, so a
schema can never be checked only partly; tests assert the verdicts agree with ``jsonschema``.

Supported: ``type`` (one or a list), ``enum``, ``const``, ``minimum``, ``maximum``,
``properties``, ``required``, ``additionalProperties`` (boolean), ``items`` (one schema),
``minItems``, ``maxItems``, ``minLength``, ``maxLength``, ``allOf``, ``if``/``then``; annotations (``$schema``, ``title``,
``description``) are ignored.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

Check = Callable[[Any], "str | None"]
"""instance → None when valid, else the first problem (``"path: what"``)."""

_ANNOTATIONS = frozenset({"$schema", "title", "description"})
_KNOWN = _ANNOTATIONS | {"type", "enum", "const", "minimum", "maximum", "properties", "required",
                         "additionalProperties", "items", "minItems", "maxItems", "minLength", "maxLength",
                         "allOf", "if", "then"}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


_TYPES: dict[str, Callable[[Any], bool]] = {
    "null": lambda v: v is None,
    "boolean": lambda v: isinstance(v, bool),
    "string": lambda v: isinstance(v, str),
    "number": _is_number,
    # JSON Schema: an integer is any number with a zero fractional part (3.0 included)
    "integer": lambda v: (isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, float) and v.is_integer()),
    "array": lambda v: isinstance(v, list),
    "object": lambda v: isinstance(v, dict),
}


def _json_equal(a: Any, b: Any) -> bool:
    """JSON equality: booleans are not numbers (``true`` ≠ ``1``), ``1`` = ``1.0``."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if _is_number(a) and _is_number(b):
        return a == b
    return type(a) is type(b) and a == b


def _first(problems: Iterable[str | None]) -> str | None:
    """The first problem found, or None."""
    for problem in problems:
        if problem is not None:
            return problem
    return None


def compile_schema(schema: dict, path: str = "") -> Check:
    """One check function for ``schema`` (see the module docstring for the keywords)."""
    unknown = set(schema) - _KNOWN
    if unknown:
        raise ValueError(f"schema{(' at ' + path) if path else ''}: unsupported keyword(s) {sorted(unknown)}")
    where = path or "message"
    checks: list[Check] = []

    if "type" in schema:
        names = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        preds = tuple(_TYPES[n] for n in names)
        label = "/".join(names)
        checks.append(lambda v: None if any(p(v) for p in preds) else f"{where}: not {label}")
    if "const" in schema:
        c = schema["const"]
        checks.append(lambda v: None if _json_equal(v, c) else f"{where}: must be {c!r}")
    if "enum" in schema:
        options = tuple(schema["enum"])
        checks.append(lambda v: None if any(_json_equal(v, o) for o in options) else f"{where}: not one of {list(options)}")
    if "minimum" in schema:
        lo = schema["minimum"]
        checks.append(lambda v: f"{where}: {v} < {lo}" if _is_number(v) and v < lo else None)
    if "maximum" in schema:
        hi = schema["maximum"]
        checks.append(lambda v: f"{where}: {v} > {hi}" if _is_number(v) and v > hi else None)
    if "minItems" in schema:
        n_min = schema["minItems"]
        checks.append(lambda v: f"{where}: fewer than {n_min} items" if isinstance(v, list) and len(v) < n_min else None)
    if "maxItems" in schema:
        n_max = schema["maxItems"]
        checks.append(lambda v: f"{where}: more than {n_max} items" if isinstance(v, list) and len(v) > n_max else None)
    # string lengths count code points, as JSON Schema does (Python's len of a str)
    if "minLength" in schema:
        c_min = schema["minLength"]
        checks.append(lambda v: f"{where}: shorter than {c_min}" if isinstance(v, str) and len(v) < c_min else None)
    if "maxLength" in schema:
        c_max = schema["maxLength"]
        checks.append(lambda v: f"{where}: longer than {c_max}" if isinstance(v, str) and len(v) > c_max else None)
    if "items" in schema:
        item = compile_schema(schema["items"], f"{path}[]")

        checks.append(lambda v: _first(map(item, v)) if isinstance(v, list) else None)
    if "required" in schema:
        required = tuple(schema["required"])

        def has_required(v: Any) -> str | None:
            if isinstance(v, dict):
                for k in required:
                    if k not in v:
                        return f"{where}: {k!r} is a required property"
            return None
        checks.append(has_required)
    props = {k: compile_schema(s, f"{path}/{k}" if path else k) for k, s in schema.get("properties", {}).items()}
    if props:
        checks.append(lambda v: _first(props[k](x) for k, x in v.items() if k in props) if isinstance(v, dict) else None)
    if "additionalProperties" in schema:
        if not isinstance(schema["additionalProperties"], bool):
            raise ValueError(f"schema at {where}: additionalProperties must be a boolean here")
        if schema["additionalProperties"] is False:
            allowed = frozenset(schema.get("properties", {}))

            def closed(v: Any) -> str | None:
                if isinstance(v, dict):
                    extra = v.keys() - allowed
                    if extra:
                        return f"{where}: unexpected field {sorted(extra)[0]!r}"
                return None
            checks.append(closed)
    for sub in schema.get("allOf", []):
        checks.append(compile_schema(sub, path))
    if "if" in schema:
        cond = compile_schema(schema["if"], path)
        then = compile_schema(schema["then"], path) if "then" in schema else (lambda v: None)
        checks.append(lambda v: then(v) if cond(v) is None else None)
    elif "then" in schema:
        raise ValueError(f"schema at {where}: 'then' without 'if'")

    if not checks:
        return lambda v: None
    if len(checks) == 1:
        return checks[0]
    checks_t = tuple(checks)
    return lambda v: _first(c(v) for c in checks_t)
