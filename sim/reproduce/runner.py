"""Run the reproduction's row producers (every chapter's, or those ``only`` selects) with a
progress bar on stderr; each producer that fails is reported as a failing row, not a crash."""
from __future__ import annotations

import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim.reproduce import beyond, ch2, ch3, ch4, ch5, ch6
from sim.reproduce.context import Context
from sim.reproduce.rows import row

PRODUCERS = (*ch2.PRODUCERS, *ch3.PRODUCERS, *ch4.PRODUCERS, *ch5.PRODUCERS, *ch6.PRODUCERS, *beyond.PRODUCERS)
"""(thesis item, producer) in report order."""
ITEMS = tuple(item for item, _ in PRODUCERS)


def select(only: Sequence[str] = ()) -> list[tuple[str, Any]]:
    """The producers whose item starts with one of ``only`` (all when empty); ValueError when
    a filter matches none."""
    if not only:
        return list(PRODUCERS)
    chosen = [(item, fn) for item, fn in PRODUCERS if any(item.startswith(o) or o.startswith(item) for o in only)]
    unknown = [o for o in only if not any(item.startswith(o) or o.startswith(item) for item in ITEMS)]
    if unknown:
        raise ValueError(f"--only {unknown[0]}: no such item (items: {', '.join(ITEMS)})")
    return chosen


def run(out: Path, quick: bool = False, only: Sequence[str] = (), stream=None) -> tuple[list[dict], Context, float]:
    """All selected rows (``only`` also filters rows by id prefix), the run's context (its
    ``timing``: wall seconds per item) and the run's wall time (s)."""
    from slave.calibrate import ProgressBar
    stream = sys.stderr if stream is None else stream
    bar = ProgressBar(stream)
    chosen = select(only)
    state = {"done": 0, "label": ""}

    def progress(message: str) -> None:
        bar(state["done"], len(chosen), state["label"])
        stream.write(f"  {message[:70]:<70}")
        stream.flush()

    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(out, quick=quick, progress=progress)
    rows: list[dict] = []
    t0 = time.monotonic()
    for item, fn in chosen:
        state["label"] = item
        progress("")
        t_item = time.monotonic()
        try:
            rows.extend(fn(ctx))
        except Exception as exc:                      # a producer's failure is a failing row
            detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
            rows.append(row(f"{item}/run", f"the {item} producer ran to the end", None, None, "",
                            {"min": 1.0}, "a producer must run", f"catheter-sim reproduce --only {item}",
                            note=f"failed: {detail}"))
        ctx.timing[item] = round(time.monotonic() - t_item, 1)
        state["done"] += 1
    bar(len(chosen), len(chosen), "done")
    bar.close()
    if only:
        rows = [r for r in rows if any(r["id"].startswith(o) or o.startswith(r["id"].split("/")[0]) for o in only)]
    return rows, ctx, time.monotonic() - t0
