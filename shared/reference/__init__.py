"""The thesis' tables and key figures as project data (``thesis_tables.json`` beside this module).

The numbers are the thesis' own, in its units (mm, deg, gf, s, Hz), keyed by the table, figure,
equation or section they come from. The reproduction report (``catheter-sim reproduce``) puts
the simulated bench's results beside them, and tests check against them; nothing here reads a
file outside the package.
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any

PATH = Path(__file__).with_name("thesis_tables.json")
FORMAT = "catheter-thesis-tables"


@lru_cache(maxsize=1)
def _load() -> dict[str, Any]:
    data = json.loads(PATH.read_text())
    if data.get("format") != FORMAT:
        raise ValueError(f"{PATH}: not a {FORMAT} file")
    return data


def thesis_tables() -> dict[str, Any]:
    """The whole data file as a dict (a fresh copy: callers may modify it)."""
    return json.loads(json.dumps(_load()))


def thesis_value(key: str) -> Any:
    """One entry by a dotted path, e.g. ``"table6_2_fti.ratio"`` or
    ``"table5_3_confusion_catheter1.P.0.0"`` (integers index lists). KeyError names the path."""
    node: Any = _load()
    for part in key.split("."):
        try:
            node = node[int(part)] if isinstance(node, list) else node[part]
        except (KeyError, IndexError, ValueError):
            raise KeyError(f"thesis_tables.json has no {key!r} (failed at {part!r})") from None
    return json.loads(json.dumps(node))
