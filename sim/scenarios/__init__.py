"""Closed-loop scenarios: the slave's own code against the simulated bench, faster than real time.

``run_scenario(name, pairs)`` runs one by name with ``key=value`` settings and returns its
metrics (the metric keys of docs/commands.md, plus scenario-specific ones, and ``rod_solves_failed``: rod solves of
its closed-loop benches that found no equilibrium, whose recorded states are flagged); the
slave runs on a calibration file (``calibration=FILE``, else the bench's own,
``sim.scenarios.calibration``), the bench is a named one (``bench``, :data:`sim.config.BENCHES`).
Settings common to all: ``duration_s``, ``seed``, ``vision`` (``on``: the simulated camera
renders frames and the slave's frame path measures the tip markers and the tissue's marker in
them; ``off``: the camera's fast measurement model of that vision); ``bench.<key>`` and
``slave.<key>`` override
the bench's and the slave's configuration.
"""
from __future__ import annotations

import importlib
from collections.abc import Iterable
from typing import Any

from sim.scenarios.setup import parse_settings
from sim.scenarios.walls import SCENARIO_WALLS, scenario_wall

SCENARIOS: dict[str, tuple[str, str]] = {
    "static-wall": ("sim.scenarios.static_wall", "regulate the contact force on a still wall (ch. 4)"),
    "angle-track": ("sim.scenarios.angle_track", "follow a sinusoidal tip angle in free space (eq 6.1, Fig. 6.11)"),
    "moving-wall": ("sim.scenarios.moving_wall", "force control on a sinusoidal wall, FTI vs fixed handle (eq 6.2)"),
    "freq-step": ("sim.scenarios.freq_step", "tissue frequency jumps mid-run; online re-estimation (§6.4.3)"),
    "cardiac": ("sim.scenarios.cardiac", "cardiac waveform with respiration and heart-rate variability"),
    "free-sweep": ("sim.scenarios.free_sweep", "fast knob sweeps in free space: no contact may be flagged"),
}


def defaults(name: str, bench: str = "default") -> dict[str, Any]:
    """The settings a scenario takes, with their defaults on the named ``bench`` (its wall:
    ``sim.scenarios.walls.scenario_wall``)."""
    out = dict(_module(name).DEFAULTS)
    if "wall_y_mm" in out and name in SCENARIO_WALLS:
        wall = scenario_wall(name, bench)
        out["wall_y_mm"], out["tissue.tilt_deg"] = wall.y_mm, wall.tilt_deg
    return out


def variant_overrides(bench: str) -> dict[str, Any]:
    """The named bench as dotted-key overrides of the default one (the scenarios build on the
    default bench and place their own wall, so the wall's pose is left to them)."""
    from sim.config import differences, load_bench
    if bench == "default":
        load_bench(bench)
        return {}
    diff = differences(load_bench(bench), load_bench("default"))
    return {k: v for k, v in diff.items() if k not in ("tissue.point", "tissue.normal")}


def variant_bench(bench: str, overrides: dict[str, Any] | None = None):
    """The named bench as the scenarios build it (the default bench with
    :func:`variant_overrides` and then ``overrides``), at the default bench's wall; a scenario
    places its own, and the calibration session does not depend on it (the same cached file)."""
    from sim.config import with_overrides
    from sim.scenarios.setup import default_bench
    return with_overrides(default_bench(), {**variant_overrides(bench), **(overrides or {})})


def _module(name: str):
    if name not in SCENARIOS:
        raise ValueError(f"scenario {name!r}: unknown (known: {', '.join(SCENARIOS)})")
    return importlib.import_module(SCENARIOS[name][0])


def run_scenario(name: str, pairs: Iterable[str] = (), verbose: bool = False,
                 calibration: str | None = None, bench: str = "default") -> dict[str, Any]:
    """Run scenario ``name`` with ``key=value`` settings on the named bench configuration
    ``bench`` (:data:`sim.config.BENCHES`); returns the metrics dict. The slave runs on the
    calibration file at ``calibration``, else on the bench's own (recorded, fitted)."""
    from sim.scenarios.runner import collect_worlds
    from sim.scenarios.setup import use_calibration_file
    mod = _module(name)
    variant = variant_overrides(bench)
    settings, overrides, slave = parse_settings(pairs, defaults(name, bench))
    bench_overrides = {**variant, **overrides}
    use_calibration_file(calibration)
    try:
        with collect_worlds() as worlds:
            out = mod.run(settings, bench_overrides, slave, verbose=verbose)
    finally:
        use_calibration_file(None)
    out = {"scenario": name, "bench": bench, **out, "rod_solves_failed": sum(w.solve_stats["failed"] for w in worlds),
           "settings": settings}
    return out
