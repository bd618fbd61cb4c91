"""Putting a scenario together: the bench configuration, the wall placement, the calibrated
slave on the simulated devices, and ``--set`` settings.

The slave gets only what a real set-up would give it: the calibration measured on the bench
(``sim.scenarios.calibration``), the wall's normal (the set-up geometry, as the thesis placed
its force sensor) and its own configuration. It never sees the simulator's parameters.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from sim.config import BenchConfig, with_overrides
from sim.scenarios.calibration import BenchCalibration, bench_calibration
from sim.world import World
from slave.config import SlaveConfig
from slave.config import with_overrides as slave_overrides
from slave.core import SlaveCore

WALL_Y = 0.030
"""Default wall height (m): the free tip reaches it at ~41° (handle ≈ 17 mm), where the wall
force has a good lever on the tip angle."""


def default_bench() -> BenchConfig:
    """The versioned default bench (``sim/bench_default.json``), or the built-in defaults."""
    try:
        from sim.config import load_bench_config
        return load_bench_config()
    except FileNotFoundError:
        return BenchConfig()


def bench_with_wall(cfg: BenchConfig, wall_y: float) -> BenchConfig:
    """``cfg`` with the tissue wall's rest point at height ``wall_y`` (m)."""
    return with_overrides(cfg, {"tissue.point": [cfg.tissue.point[0], float(wall_y)]})


def calibration_for(cfg: BenchConfig, verbose: bool = True) -> BenchCalibration:
    """The bench calibration (independent of where the wall is placed)."""
    return bench_calibration(bench_with_wall(cfg, 0.060), verbose=verbose)


def slave_config(cfg: BenchConfig, feedback: str = "measured", rate_hz: float = 500.0,
                 overrides: Mapping[str, Any] | None = None) -> SlaveConfig:
    """Slave configuration for this set-up: contact direction = the wall's normal."""
    nx, ny = cfg.tissue.normal
    base = {"feedback": feedback, "rate_hz": rate_hz, "estimation.contact_direction": math.atan2(ny, nx)}
    base.update(overrides or {})
    return slave_overrides(SlaveConfig(), base)


def calibration_overrides(bc: BenchCalibration) -> dict[str, Any]:
    """Slave-config settings (dotted keys) that come from the bench calibration rather than
    the set-up: the tip-tissue friction and the push-branch free-tip curve of the force
    estimator. Any slave built on ``bc`` should take them (``build_slave`` does)."""
    return {"estimation.wall_friction": bc.wall_friction, "estimation.free_tip_curve": list(bc.free_tip_curve)}


def build_slave(world: World, cfg: BenchConfig, feedback: str = "measured", rate_hz: float = 500.0,
                overrides: Mapping[str, Any] | None = None, calibration: BenchCalibration | None = None,
                verbose: bool = True) -> SlaveCore:
    """A SlaveCore on the world's device twins with the bench calibration."""
    bc = calibration or calibration_for(cfg, verbose=verbose)
    overrides = {**calibration_overrides(bc), **(overrides or {})}
    from sim.scenarios.devices import tip_tracker
    config = slave_config(cfg, feedback, rate_hz, overrides)
    return SlaveCore(world.actuator, tip_tracker(world, config.estimation.contact_direction),
                     force_sensor=world.force_sensor, calibration=bc.calibration, config=config,
                     response=bc.response)


def moving_wall_bench(freq_hz: float = 0.37, amplitude: float = 0.005, wall_y: float = WALL_Y,
                      seed: int = 0, vision: bool = False) -> tuple[World, BenchConfig]:
    """A world whose wall moves sinusoidally along its normal."""
    from sim.tissue import Sinusoid
    cfg = bench_with_wall(default_bench(), wall_y)
    return World(cfg, seed=seed, motion=Sinusoid(amplitude=amplitude, freq_hz=freq_hz), vision=vision), cfg


def parse_settings(pairs: Iterable[str], defaults: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``key=value`` strings → (scenario settings, bench overrides, slave overrides).

    Scenario keys must be in ``defaults`` and take its type; ``bench.<dotted key>`` goes to
    the bench configuration, ``slave.<dotted key>`` to the slave's. ValueError names a bad key
    or value."""
    settings = dict(defaults)
    bench: dict[str, Any] = {}
    slave: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise ValueError(f"--set {pair!r}: expected key=value")
        key, raw = (p.strip() for p in pair.split("=", 1))
        if key.startswith("bench."):
            bench[key[6:]] = _json_or_str(raw)
            continue
        if key.startswith("slave."):
            slave[key[6:]] = _json_or_str(raw)
            continue
        if key not in defaults:
            raise ValueError(f"--set {key}: unknown setting (known: {', '.join(sorted(defaults))}, bench.*, slave.*)")
        settings[key] = _typed(key, raw, defaults[key])
    return settings, bench, slave


def _json_or_str(raw: str) -> Any:
    import json
    try:
        return json.loads(raw)
    except ValueError:
        return raw


def _typed(key: str, raw: str, default: Any) -> Any:
    if isinstance(default, bool):
        low = raw.lower()
        if low in ("1", "true", "on", "yes"):
            return True
        if low in ("0", "false", "off", "no"):
            return False
        raise ValueError(f"--set {key}={raw}: expected on/off")
    if isinstance(default, int):
        try:
            return int(raw)
        except ValueError:
            raise ValueError(f"--set {key}={raw}: expected an integer") from None
    if isinstance(default, float):
        try:
            v = float(raw)
        except ValueError:
            raise ValueError(f"--set {key}={raw}: expected a number") from None
        if not math.isfinite(v):
            raise ValueError(f"--set {key}={raw}: expected a finite number")
        return v
    return raw
