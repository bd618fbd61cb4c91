"""What every bench script shares; import it first (``import _bench``).

* Import path: a script run as ``python bench/NAME.py`` has ``bench/`` first on ``sys.path``,
  where ``bench/sim.py`` would shadow the ``sim`` package. Importing this module takes
  ``bench/`` off the path and puts the repository root on it, so the packages import as
  installed (or from the checkout).
* Output: :func:`emit` prints the figures as one JSON object (``--json``) or one per line.
* Timing: :func:`median_per_call` — these machines are shared and noisy, so figures are
  medians over repeats (docs/commands.md: quote medians, compare in ratios within one run).
"""
from __future__ import annotations

import json
import os
import statistics
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
REPO_ROOT = os.path.dirname(BENCH_DIR)

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != BENCH_DIR]
if REPO_ROOT not in (os.path.abspath(p or ".") for p in sys.path):
    sys.path.insert(0, REPO_ROOT)


def emit(result: Mapping[str, Any], as_json: bool) -> None:
    """Print ``result``: one JSON line, or ``key: value`` lines for a reader."""
    if as_json:
        print(json.dumps(result), flush=True)
        return
    width = max((len(str(k)) for k in result), default=0)
    for key, value in result.items():
        text = format(value, ".6g") if isinstance(value, float) else (
            json.dumps(value) if isinstance(value, (dict, list)) else str(value))
        print(f"{key:{width}s}  {text}")


def median_per_call(fn: Callable[[], Any], n: int = 1, repeats: int = 5) -> float:
    """Median wall-clock seconds per call of ``fn`` over ``repeats`` rounds of ``n`` calls."""
    if n < 1 or repeats < 1:
        raise ValueError(f"n, repeats: must be >= 1, got {n}, {repeats}")
    rounds = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        rounds.append((time.perf_counter() - t0) / n)
    return statistics.median(rounds)
