"""Putting a scenario together: the bench configuration, the wall placement, the calibrated
slave on the simulated devices, and ``--set`` settings.

The slave gets only what a real set-up would give it: a calibration file (recorded on the
bench and fitted by ``catheter-slave calibrate``'s code, ``sim.scenarios.calibration``, or one
given with ``--calibration FILE``), the wall's normal as the operator gives it (the set-up's
normal, turned by ``normal_error_deg`` to model an operator's misjudgement) and its own
configuration. It never sees the simulator's parameters.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from shared.calibration import Calibration, load_calibration
from sim.config import BenchConfig, with_overrides
from sim.scenarios.calibration import bench_calibration
from sim.scenarios.walls import Wall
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


def bench_with_wall(cfg: BenchConfig, wall_y: float, tilt_deg: float = 0.0) -> BenchConfig:
    """``cfg`` with the tissue wall's rest point at height ``wall_y`` (m), its normal −y turned by
    ``tilt_deg`` (``sim.scenarios.walls.Wall``)."""
    return with_overrides(cfg, Wall(wall_y * 1e3, tilt_deg).overrides(cfg.tissue.point[0]))


def full_travel_force_gf(cfg: BenchConfig, start: float = 0.014, speed: float = 0.0005, seed: int = 0) -> float:
    """Largest true contact force (gf) on ``cfg``'s still wall while the knob creeps from
    ``start`` (m) to the end of its travel at ``speed`` (m/s) and rests there for five creep
    time constants, no slave in the loop: what any controller could get out of the catheter
    on that wall."""
    from shared.units import GF
    a = cfg.actuation
    world = World(cfg, seed=seed, handle0=start)
    world.actuator.command(a.stage_max, speed)
    t_end = (a.stage_max - start) / speed + 5.0 * a.creep_s
    best, t = 0.0, 0.0
    while t < t_end:
        t += 0.01
        world.advance(t)
        best = max(best, world.truth().force_magnitude)
    return best / GF


_FILES: dict[str, Calibration] = {}


def use_calibration_file(path: str | None) -> None:
    """Make every slave the scenarios build run on the calibration file at ``path`` (None: the
    bench's own, recorded and fitted)."""
    _FILES.pop("given", None)
    if path is not None:
        _FILES["given"] = load_calibration(path)


def calibration_for(cfg: BenchConfig, verbose: bool = True) -> Calibration:
    """The calibration file the slave runs on: the one given (``use_calibration_file``), else a
    session recorded on this bench and fitted (cached; independent of where the wall stands)."""
    return _FILES.get("given") or bench_calibration(cfg, verbose=verbose)


def operator_normal(cfg: BenchConfig, error_deg: float = 0.0) -> float:
    """The contact direction (rad) the operator gives the slave: the wall's normal of the
    set-up, turned by ``error_deg`` (a misjudged normal)."""
    nx, ny = cfg.tissue.normal
    return math.atan2(ny, nx) + math.radians(error_deg)


RENDERED_TIP_SIGMA = 0.04e-3
"""The tip position σ (m) a set-up with rendered frames gives the slave
(``estimation.tip_position_sigma``): the slave's vision finds the tip in them to ~0.02 mm per
frame (its spread about the simulator's true tip on the 5 mm / 1 Hz moving wall), taken
twice for margin; the fast camera keeps the slave's default (0.12 mm, its markers' 0.3 px)."""


def slave_config(cfg: BenchConfig, feedback: str = "measured", rate_hz: float = 500.0,
                 overrides: Mapping[str, Any] | None = None, normal_error_deg: float = 0.0,
                 vision: bool = False) -> SlaveConfig:
    """Slave configuration for this set-up: contact direction = the operator's wall normal;
    with rendered frames (``vision``) the camera's tip position σ of ``RENDERED_TIP_SIGMA``."""
    base = {"feedback": feedback, "rate_hz": rate_hz,
            "estimation.contact_direction": operator_normal(cfg, normal_error_deg)}
    if vision:
        base["estimation.tip_position_sigma"] = RENDERED_TIP_SIGMA
    base.update(overrides or {})
    return slave_overrides(SlaveConfig(), base)


SENSORS = ("camera", "strain", "camera+strain")
"""The ``sensors`` setting: which tip-angle sources the slave gets."""


def build_slave(world: World, cfg: BenchConfig, feedback: str = "measured", rate_hz: float = 500.0,
                overrides: Mapping[str, Any] | None = None, calibration: Calibration | None = None,
                verbose: bool = True, normal_error_deg: float = 0.0, sensors: str = "camera") -> SlaveCore:
    """A SlaveCore on the world's device twins, built from a calibration file alone; ``sensors``
    (one of :data:`SENSORS`) says whether it gets the camera, the optical strain sensor or both."""
    from sim.scenarios.devices import tip_tracker
    if sensors not in SENSORS:
        raise ValueError(f"--set sensors={sensors}: expected one of {', '.join(SENSORS)}")
    cal = calibration or calibration_for(cfg, verbose=verbose)
    config = slave_config(cfg, feedback, rate_hz, overrides, normal_error_deg, vision=world.vision)
    tracker = tip_tracker(world, config.estimation.contact_direction) if "camera" in sensors else None
    return SlaveCore(world.actuator, tracker, force_sensor=world.force_sensor, calibration=cal, config=config,
                     strain=world.strain_sensor if "strain" in sensors else None)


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
