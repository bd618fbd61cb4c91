"""One result row of the reproduction and the rule that decides its ``pass``.

A row (``results.json``; JSON-ready dict) holds ``id`` (``<thesis item>/<case>/<quantity>``,
e.g. ``table-6.1/0.25Hz/delay_s``), ``what``, ``thesis`` (the thesis' value from the project's
data file, or null where the thesis gives none), ``measured`` (null when the run could not
measure it), ``unit``, ``tolerance`` (``{"min": x}``, ``{"max": x}`` or both: a band) with its
``reason``, ``pass``, ``fitted`` (the bench was fitted to this very number, so agreement is by
construction, not a validation), ``command`` (the individual command line that measures it)
and, where useful, ``note``.

``pass`` is computed here from ``measured`` and ``tolerance`` only: a row without a measured
value fails.
"""
from __future__ import annotations

import math
from typing import Any


def passes(measured: float | None, tolerance: dict[str, float]) -> bool:
    """Whether ``measured`` lies within ``tolerance`` (inclusive bounds)."""
    if measured is None or not math.isfinite(measured):
        return False
    lo, hi = tolerance.get("min"), tolerance.get("max")
    return (lo is None or measured >= lo) and (hi is None or measured <= hi)


def check_tolerance(tolerance: dict[str, float], where: str) -> dict[str, float]:
    """``tolerance`` validated: keys ``min``/``max`` only, at least one, finite, min ≤ max."""
    keys = set(tolerance)
    if not keys or keys - {"min", "max"}:
        raise ValueError(f"{where}: tolerance must have 'min' and/or 'max', got {sorted(keys)}")
    for k, v in tolerance.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ValueError(f"{where}: tolerance {k} must be a finite number, got {v!r}")
    if keys == {"min", "max"} and tolerance["min"] > tolerance["max"]:
        raise ValueError(f"{where}: tolerance min exceeds max")
    return {k: round(float(v), 9) for k, v in sorted(tolerance.items())}


def band(thesis: float, rel: float) -> dict[str, float]:
    """The tolerance ``thesis`` ± ``rel`` (relative)."""
    lo, hi = sorted((thesis * (1 - rel), thesis * (1 + rel)))
    return {"min": lo, "max": hi}


def _finite(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def row(id: str, what: str, thesis: float | None, measured: float | None, unit: str, tolerance: dict[str, float],
        reason: str, command: str, fitted: bool = False, note: str | None = None) -> dict[str, Any]:
    """A result row; ``pass`` computed from ``measured`` and ``tolerance``."""
    tol = check_tolerance(tolerance, id)
    m = _finite(measured)
    t = _finite(thesis)
    out = {"id": id, "what": what, "thesis": None if t is None else round(t, 9), "measured": m, "unit": unit, "tolerance": tol,
           "reason": reason, "pass": passes(m, tol), "fitted": bool(fitted), "command": command}
    if note:
        out["note"] = note
    return out


def unavailable(id: str, what: str, thesis: float | None, unit: str, tolerance: dict[str, float], reason: str,
                command: str, missing: str) -> dict[str, Any]:
    """A row the run could not measure because a capability is missing: ``measured`` null,
    ``pass`` false, ``note`` saying what is missing."""
    return row(id, what, thesis, None, unit, tolerance, reason, command, note=f"not measured: {missing}")


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts of the run: rows, passed, failed, unmeasured, fitted; and the failing ids."""
    return {"rows": len(rows), "passed": sum(r["pass"] for r in rows), "failed": sum(not r["pass"] for r in rows),
            "unmeasured": sum(r["measured"] is None for r in rows), "fitted": sum(r["fitted"] for r in rows),
            "with_thesis_value": sum(r["thesis"] is not None for r in rows),
            "failing": [r["id"] for r in rows if not r["pass"]]}
