"""Closed-loop scenarios: the slave's own code against the simulated bench, faster than real time.

``run_scenario(name, pairs)`` runs one by name with ``key=value`` settings and returns its
metrics (the metric keys of docs/commands.md, plus scenario-specific ones). Settings common to all: ``duration_s``,
``seed``, ``vision`` (``on``: the simulated camera renders frames and the slave's frame path
measures the tip markers and the tissue's marker in them; ``off``: the camera's fast measurement
model of that vision); ``bench.<key>`` and ``slave.<key>`` override
the bench's and the slave's configuration.
"""
from __future__ import annotations

import importlib
from collections.abc import Iterable
from typing import Any

from sim.scenarios.setup import parse_settings

SCENARIOS: dict[str, tuple[str, str]] = {
    "static-wall": ("sim.scenarios.static_wall", "regulate the contact force on a still wall (ch. 4)"),
    "angle-track": ("sim.scenarios.angle_track", "follow a sinusoidal tip angle in free space (eq 6.1, Fig. 6.11)"),
    "moving-wall": ("sim.scenarios.moving_wall", "force control on a sinusoidal wall, FTI vs fixed handle (eq 6.2)"),
    "freq-step": ("sim.scenarios.freq_step", "tissue frequency jumps mid-run; online re-estimation (§6.4.3)"),
    "cardiac": ("sim.scenarios.cardiac", "cardiac waveform with respiration and heart-rate variability"),
}


def defaults(name: str) -> dict[str, Any]:
    """The settings a scenario takes, with their defaults."""
    return dict(_module(name).DEFAULTS)


def _module(name: str):
    if name not in SCENARIOS:
        raise ValueError(f"scenario {name!r}: unknown (known: {', '.join(SCENARIOS)})")
    return importlib.import_module(SCENARIOS[name][0])


def run_scenario(name: str, pairs: Iterable[str] = (), verbose: bool = False) -> dict[str, Any]:
    """Run scenario ``name`` with ``key=value`` settings; returns the metrics dict."""
    mod = _module(name)
    settings, bench, slave = parse_settings(pairs, mod.DEFAULTS)
    out = mod.run(settings, bench, slave, verbose=verbose)
    out = {"scenario": name, **out, "settings": settings}
    return out
