"""The simulated bench's configuration: every physical parameter in one versioned place.

The default bench lives in ``sim/bench_default.json`` (``"version": 1``); its actuation
parameters come from ``sim/identify.py`` (fit against thesis Table 6.1). All values are SI
(m, rad, N, s) unless the name carries another unit (``_deg``, ``_mm``). Sections:

* ``catheter`` (:class:`CatheterConfig`) — the 7-Fr unidirectional catheter: 65 mm flexing
  section + 15 mm rigid ablation tip (thesis ch. 5), bending stiffness, the pull-wire
  curvature profile (~0 at the base, rising over the first 2 cm, constant 2-6 cm, ~0 on the
  rigid tip), the compliant base in the sheath (rotation and slip springs), marker positions.
* ``actuation`` (:class:`ActuationConfig`) — stage limits and the pull-wire chain (lags,
  creep, distributed wire friction/backlash, handle→curvature power map of eq 3.12's form).
* ``tissue`` (:class:`TissueConfig`) — flat artificial-tissue wall: rest pose, stiffness,
  damping, Coulomb friction; linear (``wall``) or soft (``soft``) normal law, side contact.
* ``force_sensor`` (:class:`ForceSensorConfig`) — Nano17-like sensor under the tissue.
* ``camera`` (:class:`sim.camera.CameraConfig`) — side camera (owned by the render module).
* ``sim`` (:class:`StepConfig`) — integration step and rod-solve period.

Named variants beside the default (``sim/bench_<name>.json``, same format): ``catheter2``,
``fr8``, ``worn`` (:func:`load_bench`). Each effect the slave does not model is off in the
default and switched by one key: ``actuation.wire_hysteresis_mm``,
``actuation.sheath_static_ratio``/``sheath_elements``, ``actuation.wear_slack_mm_per_m``,
``tissue.model``, ``tissue.side_contact``, ``camera.out_of_plane_deg``,
``force_sensor.thermal_drift_n``.

``with_overrides(cfg, {"tissue.stiffness": 120.0})`` returns a modified copy; unknown keys
or bad values raise ValueError naming the parameter.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from sim.camera import CameraConfig

CONFIG_VERSION = 1
DEFAULT_PATH = Path(__file__).with_name("bench_default.json")
BENCHES = ("default", "catheter2", "fr8", "worn")
"""Named bench configurations: ``sim/bench_<name>.json`` (see :func:`load_bench`)."""
TISSUE_MODELS = ("wall", "soft")


def _check(name: str, value: float, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise ValueError(f"{name} must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise ValueError(f"{name} must be <= {hi}, got {value!r}")


@dataclass(frozen=True)
class CatheterConfig:
    """Geometry and elasticity of the catheter's distal section (SI)."""

    flex_length: float = 0.065
    """Flexing section from the sheath exit (base point) to the rigid tip, m (thesis ch. 5)."""
    tip_length: float = 0.015
    """Rigid ablation tip, m."""
    diameter: float = 7.0 / 3.0 * 1e-3
    """Outer diameter, m (7 Fr = 7/3 mm)."""
    ei: float = 2.0e-3
    """Bending stiffness E·I of the flexing section, N·m² (7-Fr braided shaft; thesis §2.3 uses
    6e-4 nominal for a 5-Fr tip). With the base spring, ~13 N/m laterally at the tip."""
    segments: int = 40
    """Discrete rod segments over the flexing section."""
    ramp_length: float = 0.020
    """Pull-wire curvature rises linearly from 0 at the base over this length, m."""
    plateau_end: float = 0.060
    """Curvature constant from ``ramp_length`` up to here, then falls linearly to 0 at the rigid tip, m."""
    base_rot_stiffness: float = 0.2
    """Rotational spring of the body at the sheath exit, N·m/rad (compliant base, Table 3.3)."""
    base_slip_stiffness: float = 300.0
    """Axial spring of the body sliding in the sheath, N/m."""
    marker_offsets: tuple[float, float] = (0.003, 0.011)
    """Proximal and distal red markers: distance from the proximal end of the rigid tip, m."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "marker_offsets", tuple(float(v) for v in self.marker_offsets))
        for n in ("flex_length", "diameter", "ei", "ramp_length", "plateau_end"):
            _check(f"catheter.{n}", getattr(self, n), 0.0, lo_open=True)
        _check("catheter.tip_length", self.tip_length, 0.0)
        _check("catheter.base_rot_stiffness", self.base_rot_stiffness, 0.0, lo_open=True)
        _check("catheter.base_slip_stiffness", self.base_slip_stiffness, 0.0, lo_open=True)
        if isinstance(self.segments, bool) or int(self.segments) != self.segments or not 4 <= self.segments <= 2000:
            raise ValueError(f"catheter.segments must be a whole number in 4..2000, got {self.segments!r}")
        if not self.ramp_length < self.plateau_end <= self.flex_length:
            raise ValueError("catheter: need ramp_length < plateau_end <= flex_length")
        a, b = self.marker_offsets
        if len(self.marker_offsets) != 2 or not 0.0 <= a < b <= self.tip_length:
            raise ValueError("catheter.marker_offsets must be (proximal, distal) with 0 <= proximal < distal <= tip_length")


@dataclass(frozen=True)
class ActuationConfig:
    """Linear stage on the handle knob and the pull-wire chain to the tip curvature.

    Chain (see :mod:`sim.actuation`): stage position d → wire lag (``lag_s``) and viscoelastic
    creep (fraction ``creep_frac`` relaxing with ``creep_s``) → distributed wire friction: each
    rod joint's wire drive follows through a play (backlash) of half-width growing from
    ``play_base_mm`` at the base to ``play_tip_mm`` at the distal end; the shaft, compressed by
    the wire tension, retracts into the sheath by ``shortening``·w through a play of
    ``sheath_play_mm`` (the rest position of the base slip spring) → the bending trails its
    drive by ``tip_lag_s`` → capstan friction (``wire_friction``, reversing over
    ``friction_transition_mm``) redistributes the bending along the section → curvature from
    the power map of eq 3.12's form,
    ``phi_free_deg(u) = map_gain_deg·((max(u_mm − slack_mm, 0) + 1)^map_exponent − 1)``,
    spread over the curvature profile. The default values are the fit of ``sim/identify.py``.
    """

    stage_min: float = 0.0
    """Stage travel, m."""
    stage_max: float = 0.021
    max_speed: float = 0.020
    """Stage speed limit, m/s (Zaber T-LSM, thesis §6.2)."""
    max_accel: float = 0.20
    """Stage acceleration limit, m/s²."""
    map_gain_deg: float = 0.002744
    map_exponent: float = 3.418
    slack_mm: float = 9.991e-10
    """Dead band of the pull wire: drive taken up before it starts to bend the section, mm."""
    play_base_mm: float = 0.49
    play_tip_mm: float = 0.9869
    lag_s: float = 0.1131
    creep_frac: float = 0.467
    creep_s: float = 2.243
    tip_lag_s: float = 0.03526
    """Viscoelastic lag of the section's bending behind its wire drive, s."""
    shortening: float = 0.4843
    """Axial retraction of the body into the sheath per unit of wire pull (shaft compression
    under the wire tension), m/m."""
    sheath_play_mm: float = 1.629
    """Half-width of the play of that retraction (friction of the body in the sheath), mm."""
    wire_friction: float = 0.2901
    """Capstan friction coefficient of the wire in its lumen: pulling, the wire tension (and so
    the curvature) falls off along the section as exp(−μθ) with θ the bend accumulated from
    the base; releasing, friction reverses and it grows as exp(+μθ)."""
    friction_transition_mm: float = 0.3069
    """Wire travel over which that friction reverses after a change of direction, mm."""
    wire_drag_s: float = 0.0
    """Viscous drag of the wire sliding in its lumen, as the time constant c·r²·P₀·L/EI, s
    (c drag per length per speed, r wire offset, P₀ integrated curvature profile): a tip-angle
    rate Φ̇ moves bending toward the base by ``wire_drag_s``·Φ̇ (rad, per joint weighted by
    the drag's tension gradient) while pulling and toward the tip while releasing; the free
    tip angle is unchanged."""
    wire_hysteresis_mm: float = 0.0
    """Height of a smooth, saturating hysteresis of the wire in its lumen (a Dahl-type
    friction: exponential transitions, not eq 3.12's power-law branches): the drive trails the
    wire by up to this much in the direction of travel, mm. 0 = off."""
    wire_hysteresis_travel_mm: float = 1.0
    """Wire travel over which that hysteresis reverses (its e-folding length), mm."""
    sheath_static_ratio: float = 1.0
    """Static over kinetic friction of the body in the sheath: above 1 the body's retraction
    sticks until the shortening pulls ``sheath_static_ratio`` times the play's half-width away,
    then slips back to the kinetic play (stick-slip). 1 = the plain play."""
    sheath_elements: int = 1
    """Contact points of the body along the sheath, each sticking and slipping on its own
    (their kinetic half-widths spread evenly over 0.5-1.5 × ``sheath_play_mm``); the body's
    retraction is their mean. 1 = one contact (with ratio 1: the plain play)."""
    wear_slack_mm_per_m: float = 0.0
    """Wear of the actuation (thesis Fig. 6.19: the worn catheter bends less for the same knob
    travel): the pull wire's dead band grows by this much per metre of wire travel
    accumulated, mm/m. 0 = no wear."""
    wear_age_m: float = 0.0
    """Wire travel accumulated before the session starts, m (the catheter's age)."""

    def __post_init__(self) -> None:
        _check("actuation.stage_min", self.stage_min, 0.0)
        _check("actuation.stage_max", self.stage_max, 0.0, lo_open=True)
        if self.stage_max <= self.stage_min:
            raise ValueError("actuation.stage_max must exceed actuation.stage_min")
        for n in ("max_speed", "max_accel", "map_gain_deg", "map_exponent", "lag_s", "creep_s", "tip_lag_s"):
            _check(f"actuation.{n}", getattr(self, n), 0.0, lo_open=True)
        _check("actuation.play_base_mm", self.play_base_mm, 0.0, 10.0)
        _check("actuation.slack_mm", self.slack_mm, 0.0, 15.0)
        _check("actuation.play_tip_mm", self.play_tip_mm, 0.0, 10.0)
        _check("actuation.creep_frac", self.creep_frac, 0.0, 0.99)
        _check("actuation.shortening", self.shortening, 0.0, 2.0)
        _check("actuation.sheath_play_mm", self.sheath_play_mm, 0.0, 10.0)
        _check("actuation.wire_friction", self.wire_friction, 0.0, 2.0)
        _check("actuation.friction_transition_mm", self.friction_transition_mm, 0.01, 10.0)
        _check("actuation.wire_drag_s", self.wire_drag_s, 0.0, 100.0)
        _check("actuation.wire_hysteresis_mm", self.wire_hysteresis_mm, 0.0, 10.0)
        _check("actuation.wire_hysteresis_travel_mm", self.wire_hysteresis_travel_mm, 0.01, 50.0)
        _check("actuation.sheath_static_ratio", self.sheath_static_ratio, 1.0, 5.0)
        if isinstance(self.sheath_elements, bool) or int(self.sheath_elements) != self.sheath_elements \
                or not 1 <= self.sheath_elements <= 64:
            raise ValueError(f"actuation.sheath_elements must be a whole number in 1..64, got {self.sheath_elements!r}")
        _check("actuation.wear_slack_mm_per_m", self.wear_slack_mm_per_m, 0.0, 100.0)
        _check("actuation.wear_age_m", self.wear_age_m, 0.0, 1e4)


@dataclass(frozen=True)
class TissueConfig:
    """Flat artificial-tissue wall; moved along its normal by the motion object.

    The default bench has a horizontal wall (normal −y) that the free tip touches at a 15 mm
    knob displacement; pushing further presses the tip into it (~40 gf at 21 mm), like the
    thesis' tissue on the force sensor that pushes back vertically on the bending tip.
    ``sim.world.tissue_across_tip_path`` places a wall across the tip's path instead.
    """

    point: tuple[float, float] = (0.06955, 0.02273)
    """A point of the wall surface at rest, base frame, m."""
    normal: tuple[float, float] = (0.0, -1.0)
    """Unit outward normal of the surface (pointing toward the catheter)."""
    stiffness: float = 100.0
    """Normal contact stiffness, N/m (artificial tissue, ~50-200 N/m)."""
    damping: float = 0.5
    """Normal contact damping, N·s/m."""
    friction: float = 0.3
    """Coulomb friction coefficient between tip and tissue."""
    tangential_stiffness: float = 400.0
    """Penalty stiffness of the stuck (not sliding) contact point, N/m."""
    model: str = "wall"
    """Normal law: ``wall`` (linear Kelvin-Voigt penalty, :mod:`sim.contact`) or ``soft``
    (Hunt-Crossley indentation, nonlinear in depth with depth-scaled damping,
    :mod:`sim.soft_tissue`; ``stiffness`` and ``damping`` are then its tangent values at
    ``soft_depth_mm``)."""
    soft_exponent: float = 1.5
    """Exponent n of the soft tissue's force-depth law F = K pⁿ (1.5: Hertzian indentation)."""
    soft_depth_mm: float = 2.0
    """Indentation at which the soft tissue's tangent stiffness is ``stiffness``, mm."""
    side_contact: bool = False
    """The side of the rigid tip touches the tissue too: the proximal end of the rigid tip
    gets its own contact with the same law (a tip lying on the tissue touches at both ends),
    besides its distal end."""
    marker_offset: float = 0.015
    """Where the tissue's blue disc marker sits: signed distance along the surface tangent
    (−n_y, n_x) from ``point``, m — beside the tip's contact place, so the catheter does not
    hide it."""
    marker_depth: float = 0.004
    """Depth of the marker's centre behind the surface (inside the drawn tissue slab), m."""
    marker_diameter: float = 0.003
    """Marker disc diameter, m."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", tuple(float(v) for v in self.point))
        object.__setattr__(self, "normal", tuple(float(v) for v in self.normal))
        if len(self.point) != 2 or not all(math.isfinite(v) for v in self.point):
            raise ValueError(f"tissue.point must be two finite numbers, got {self.point!r}")
        if len(self.normal) != 2 or not all(math.isfinite(v) for v in self.normal):
            raise ValueError(f"tissue.normal must be two finite numbers, got {self.normal!r}")
        n = math.hypot(*self.normal)
        if n < 1e-9:
            raise ValueError("tissue.normal must be non-zero")
        object.__setattr__(self, "normal", (self.normal[0] / n, self.normal[1] / n))
        _check("tissue.stiffness", self.stiffness, 0.0, lo_open=True)
        _check("tissue.damping", self.damping, 0.0)
        _check("tissue.friction", self.friction, 0.0, 5.0)
        _check("tissue.tangential_stiffness", self.tangential_stiffness, 0.0, lo_open=True)
        if self.model not in TISSUE_MODELS:
            raise ValueError(f"tissue.model must be one of {', '.join(TISSUE_MODELS)}, got {self.model!r}")
        _check("tissue.soft_exponent", self.soft_exponent, 1.0, 3.0)
        _check("tissue.soft_depth_mm", self.soft_depth_mm, 0.0, 20.0, lo_open=True)
        if not isinstance(self.side_contact, bool):
            raise ValueError(f"tissue.side_contact must be true or false, got {self.side_contact!r}")
        if not math.isfinite(self.marker_offset):
            raise ValueError(f"tissue.marker_offset must be finite, got {self.marker_offset!r}")
        _check("tissue.marker_diameter", self.marker_diameter, 0.0, 0.02, lo_open=True)
        _check("tissue.marker_depth", self.marker_depth, 0.5 * self.marker_diameter, 0.05)


@dataclass(frozen=True)
class ForceSensorConfig:
    """Nano17-like six-axis sensor under the tissue (only the planar forces are modelled)."""

    rate_hz: float = 1000.0
    resolution_n: float = 0.3 * 9.80665e-3
    """Quantisation step of the reading, N (~0.3 gf)."""
    noise_n: float = 0.15 * 9.80665e-3
    """σ of white noise per axis, N."""
    bias_n: float = 3.0 * 9.80665e-3
    """σ of the random offset per axis drawn at start-up (removed by ``bias()``), N."""
    drift_n_per_s: float = 0.002 * 9.80665e-3
    """σ of the random-walk drift rate of the offset, N/√s."""
    thermal_drift_n: float = 0.0
    """σ of the per-axis amplitude of the offset's slow thermal drift (the strain gauges
    warming up): the offset moves by A(1 − exp(−t/``thermal_tau_s``)), A drawn per axis at
    start-up, N. 0 = off."""
    thermal_tau_s: float = 300.0
    """Time constant of that drift, s."""

    def __post_init__(self) -> None:
        _check("force_sensor.rate_hz", self.rate_hz, 0.0, lo_open=True)
        for n in ("resolution_n", "noise_n", "bias_n", "drift_n_per_s", "thermal_drift_n"):
            _check(f"force_sensor.{n}", getattr(self, n), 0.0)
        _check("force_sensor.thermal_tau_s", self.thermal_tau_s, 0.0, lo_open=True)


@dataclass(frozen=True)
class StepConfig:
    """Integration settings of :class:`sim.world.World`."""

    step_s: float = 0.001
    """Fixed internal step (stage, wire chain, force sensor), s."""
    rod_period_s: float = 0.004
    """Rod static solve period, s (a whole number of steps; held in between)."""
    newton_tol: float = 1e-10
    """Newton stop: max |residual| in N·m."""
    newton_max_iter: int = 30

    def __post_init__(self) -> None:
        _check("sim.step_s", self.step_s, 1e-5, 0.01)
        _check("sim.rod_period_s", self.rod_period_s, 1e-5, 0.05)
        _check("sim.newton_tol", self.newton_tol, 0.0, lo_open=True)
        if self.newton_max_iter < 1:
            raise ValueError("sim.newton_max_iter must be >= 1")
        ratio = self.rod_period_s / self.step_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError("sim.rod_period_s must be a whole multiple of sim.step_s")

    @property
    def rod_every(self) -> int:
        """Steps per rod solve."""
        return int(round(self.rod_period_s / self.step_s))


@dataclass(frozen=True)
class BenchConfig:
    """The whole simulated bench."""

    catheter: CatheterConfig = field(default_factory=CatheterConfig)
    actuation: ActuationConfig = field(default_factory=ActuationConfig)
    tissue: TissueConfig = field(default_factory=TissueConfig)
    force_sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    sim: StepConfig = field(default_factory=StepConfig)
    version: int = CONFIG_VERSION

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (tuples as lists), the format of ``bench_default.json``."""
        def plain(v: Any) -> Any:
            if isinstance(v, tuple):
                return [plain(x) for x in v]
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            return v
        return plain(asdict(self))


_SECTIONS: dict[str, type] = {
    "catheter": CatheterConfig, "actuation": ActuationConfig, "tissue": TissueConfig,
    "force_sensor": ForceSensorConfig, "camera": CameraConfig, "sim": StepConfig,
}


def _section(name: str, cls: type, values: Mapping[str, Any]) -> Any:
    if not isinstance(values, Mapping):
        raise ValueError(f"bench config section {name!r} must be an object")
    known = {f.name for f in fields(cls)}
    data = {k: v for k, v in values.items() if not k.startswith("_")}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"unknown {name} parameter(s): {', '.join(unknown)}")
    try:
        return cls(**data)
    except TypeError as exc:
        raise ValueError(f"bad {name} section: {exc}") from None


def config_from_dict(data: Mapping[str, Any]) -> BenchConfig:
    """Build a :class:`BenchConfig` from its JSON form; keys starting with ``_`` are comments."""
    version = data.get("version")
    if version != CONFIG_VERSION:
        raise ValueError(f"bench config version must be {CONFIG_VERSION}, got {version!r}")
    unknown = sorted(k for k in data if k not in _SECTIONS and k != "version" and not k.startswith("_"))
    if unknown:
        raise ValueError(f"unknown bench config section(s): {', '.join(unknown)}")
    parts = {name: _section(name, cls, data.get(name, {})) for name, cls in _SECTIONS.items()}
    return BenchConfig(**parts, version=CONFIG_VERSION)


def load_bench_config(path: str | Path | None = None) -> BenchConfig:
    """Read a bench configuration JSON (default: ``sim/bench_default.json``)."""
    p = Path(path) if path is not None else DEFAULT_PATH
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON ({exc})") from None
    if not isinstance(data, Mapping):
        raise ValueError(f"{p}: bench config must be a JSON object")
    return config_from_dict(data)


def bench_path(name: str) -> Path:
    """The file of the named bench configuration; ValueError listing the names if unknown."""
    if name not in BENCHES:
        raise ValueError(f"unknown bench {name!r} (known: {', '.join(BENCHES)})")
    return DEFAULT_PATH if name == "default" else DEFAULT_PATH.with_name(f"bench_{name}.json")


def load_bench(name: str) -> BenchConfig:
    """A named bench configuration (:data:`BENCHES`): ``default`` (the Table 6.1 fit),
    ``catheter2`` (the thesis' second catheter, ch. 5.5.2), ``fr8`` (a stiffer 8-Fr catheter),
    ``worn`` (more play and friction, a handle map that drifts with use, Fig. 6.19)."""
    return load_bench_config(bench_path(name))


def differences(cfg: BenchConfig, base: BenchConfig) -> dict[str, Any]:
    """Dotted-key overrides that turn ``base`` into ``cfg`` (``with_overrides(base, d) == cfg``)."""
    a, b = cfg.to_dict(), base.to_dict()
    return {f"{sec}.{k}": v for sec in _SECTIONS for k, v in a[sec].items() if b[sec].get(k) != v}


def with_overrides(cfg: BenchConfig, overrides: Mapping[str, Any]) -> BenchConfig:
    """Copy of ``cfg`` with dotted-key overrides, e.g. ``{"tissue.stiffness": 120.0}``."""
    sections = {name: getattr(cfg, name) for name in _SECTIONS}
    for key, value in overrides.items():
        parts = str(key).split(".")
        if len(parts) != 2 or parts[0] not in sections:
            raise ValueError(f"unknown bench parameter {key!r} (use section.name, sections: {', '.join(_SECTIONS)})")
        sec, name = parts
        current = sections[sec]
        if name not in {f.name for f in fields(current)}:
            raise ValueError(f"unknown bench parameter {key!r}")
        old = getattr(current, name)
        if isinstance(old, tuple):
            if not isinstance(value, (list, tuple)) or len(value) != len(old):
                raise ValueError(f"{key} must be a list of {len(old)} values, got {value!r}")
            value = tuple(value)
        elif isinstance(old, int) and not isinstance(old, bool) and isinstance(value, float) and value.is_integer():
            value = int(value)
        elif isinstance(old, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        try:
            sections[sec] = replace(current, **{name: value})
        except (TypeError, ValueError) as exc:
            msg = str(exc)
            raise ValueError(msg if key in msg else f"bad value for {key}: {msg}") from None
    return BenchConfig(**sections, version=cfg.version)


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["tissue.stiffness=120", "tissue.point=[0.04,0.05]"]`` → override dict; values are
    JSON (numbers, lists, strings without quotes allowed). ValueError on a missing ``=``."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects key=value, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out[key.strip()] = value
    return out


def save_bench_config(cfg: BenchConfig, path: str | Path, notes: Mapping[str, Any] | None = None) -> None:
    """Write ``cfg`` as JSON (with optional ``_notes``)."""
    data: dict[str, Any] = {"version": cfg.version}
    if notes:
        data["_notes"] = dict(notes)
    body = cfg.to_dict()
    body.pop("version")
    data.update(body)
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


__all__ = ["BenchConfig", "CatheterConfig", "ActuationConfig", "TissueConfig", "ForceSensorConfig",
           "StepConfig", "CameraConfig", "load_bench_config", "with_overrides", "config_from_dict",
           "save_bench_config", "parse_overrides", "CONFIG_VERSION", "BENCHES", "TISSUE_MODELS", "bench_path",
           "load_bench", "differences"]
