"""Per-catheter calibration file: one versioned JSON document (SI units throughout).

Holds the geometry (flexing length, rigid tip length, diameter), the flexural rigidity EI,
the PRB 3R parameters, the handle → free-space angle map (push and pull branches, eq 3.12),
and optionally the optical strain-sensor maps (eqs 4.1, 4.2), a free-space curvature
reference and the force-index class Gaussians (chapter 5), and what the slave's controllers and
contact estimation need (version 2): the handle → tip lag/creep response, the measured delay
τ_d(f), the tip-tissue wall friction and the free tip's position against its angle.
``load_calibration`` validates everything and raises ValueError naming the offending key
(``calibration.geometry.ei`` …). ``catheter-slave calibrate`` writes the file; the slave is
built from it alone.

Layout (version 2; ``?`` marks an optional key, ``null`` an absent section; docs/calibration.md
describes each section)::

    {"version": 2, "catheter_id": "cath0", "source": "...",
     "geometry": {"flex_length": 0.065, "tip_length": 0.015, "diameter": 0.00233},
     "ei": 5.9e-4,
     "prb": {"gamma": [g0, g1, g2, g3], "k_theta": [k1, k2, k3],
             "rest"?: {"push": {"phi_free": [...], "theta": [[t1, t2, t3], ...]}, "pull"?: {...}},
             "drag"?: [d1, d2, d3]},
     "handle_map": {"push": {"a", "b", "c", "d0", "handle_range", "fit"?}, "pull": {...}},
     "strain": null | {"top": {"angle_of_voltage": {...}, "voltage_of_handle": {...} | null}, "bottom": ...},
     "free_curvature_ref": null | {"handle_m": [...], "mean_curvature_per_m": [...]},
     "force_index": null | {"labels": [...], "means": [...], "stds": [...]},
     "tip_compliance"?: null | {"slip_m_per_n", "rotation_rad_per_nm", "bending_per_nm2",
                                "ranges": {"labels": [...], "means": [...], "stds": [...]}},
     "response": {"lag_s", "creep_frac", "creep_s", "dead_time_s", "fit_rmse"?, "tip_lag_s"?},
     "delay": {"freqs_hz": [...], "delays_s": [...]},
     "wall_friction": mu,
     "free_tip": {"phi_free": [...], "x": [...], "y": [...]},
     "force_gain"?: g}

* ``response`` (§6.3.2): the effective handle the static map sees follows the knob d as
  y' = (d − y)/lag_s, z' = (y − z)/creep_s, d_eff = (1 − creep_frac)·y + creep_frac·z, delayed
  by dead_time_s (s), and the tip angle follows the hysteresis map's output of it with the
  first-order lag tip_lag_s (s; absent: 0); ``fit_rmse`` is the fit's tip-angle RMSE (rad).
  The slave's actuation inverse cancels the creep share and its controllers look ahead by the
  phase delay of what is left.
* ``delay`` (Table 6.1, eq 6.1): the measured free-space phase delay τ_d (s) of the tip angle
  behind a sinusoidal knob motion at each frequency (Hz, strictly increasing) of the
  calibration's frequency sweep: the plant's handle → tip delay as a table, interpolated
  linearly and held beyond its ends.
* ``wall_friction``: Coulomb coefficient μ of the tip on the tissue (the lean of the measured
  force about the wall normal while the tip slides).
* ``force_gain`` (optional, absent: 1): the factor g on the PRB's sensorless force, fitted so
  that g·F_PRB matches the force sensor over the calibration's sliding presses (the PRB 3R is
  an approximation of a continuous catheter: on some catheters it reads a few percent high or
  low, by the same factor on every wall).
* ``free_tip``: the free tip's position (x, y in m, as the camera sees it, the body's slip in
  the sheath included) against its angle φ (rad, strictly increasing) on the push branch of
  the free-space sweep; the slave's position channel of contact detection projects it on the
  contact direction.

Sections other branches add (e.g. ``strain``) are optional: a file without them loads. A
version-1 file (no response, delay, wall_friction or free_tip) loads with a warning naming
what it lacks; the slave then runs without those models (no lag/creep, no delay look-ahead
from the response, no friction, no position channel of contact detection).
"""
from __future__ import annotations

import json
import os
import tempfile
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from shared.models import prb3r
from shared.models._check import finite_array, non_negative, positive
from shared.models.maps import HandleAngleMap, HysteresisMap, StrainFiber, _keys

SCHEMA_VERSION = 2
READABLE_VERSIONS = (1, 2)
V2_SECTIONS = ("response", "delay", "wall_friction", "free_tip")
"""What version 2 added: a version-1 file lacks these."""
FORCE_GAIN_RANGE = (0.5, 2.0)
"""Accepted force gains: beyond them the PRB is not a model of the catheter (refit it)."""


def _force_gain(v, where: str) -> float:
    """``v`` as a force gain (ValueError naming ``where`` unless a number in FORCE_GAIN_RANGE)."""
    lo, hi = FORCE_GAIN_RANGE
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
        raise ValueError(f"{where} must be a number in [{lo:g}, {hi:g}], got {v!r}")
    return float(v)


_ROOT = "calibration"


def _wrap(where: str, fn, *args):
    try:
        return fn(*args)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(where) else f"{where}: {msg}") from None


@dataclass(frozen=True)
class Geometry:
    """Lengths in m: the flexing section, the rigid ablation tip beyond it, the diameter."""

    flex_length: float
    tip_length: float
    diameter: float

    def __post_init__(self) -> None:
        positive("flex_length", self.flex_length)
        non_negative("tip_length", self.tip_length)
        positive("diameter", self.diameter)

    def to_dict(self) -> dict:
        return {"flex_length": self.flex_length, "tip_length": self.tip_length, "diameter": self.diameter}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> Geometry:
        _keys(d, {"flex_length", "tip_length", "diameter"}, where)
        return _wrap(where, lambda: cls(float(d["flex_length"]), float(d["tip_length"]), float(d["diameter"])))


@dataclass(frozen=True)
class RestTable:
    """The free configuration of the actuated section along one knob branch: PRB rest angles
    Θ⁰1..Θ⁰3 (rad) against the free tip angle φ (rad), measured in the free-space sweep.

    Rows are strictly increasing in φ and each sums to its φ (Θ⁰1 + Θ⁰2 + Θ⁰3 = φ, the tip
    angle of a 3R chain). Between rows the angles are interpolated linearly, which keeps that
    sum; beyond the ends the end row is extended by the remainder spread as a tip moment
    would spread it (∝ 1/k_i, ``spread``)."""

    phi_free: tuple[float, ...]
    theta: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        phi = finite_array("phi_free", self.phi_free)
        th = finite_array("theta", self.theta)
        if phi.ndim != 1 or phi.size < 2:
            raise ValueError("phi_free must be a list of >= 2 angles")
        if th.shape != (phi.size, 3):
            raise ValueError(f"theta must hold one [t1, t2, t3] row per phi_free entry, got shape {th.shape}")
        if np.any(np.diff(phi) <= 0):
            raise ValueError("phi_free must be strictly increasing")
        if np.any(np.abs(th.sum(axis=1) - phi) > 1e-6):
            raise ValueError("theta: every row must sum to its phi_free (the chain's tip angle)")
        object.__setattr__(self, "phi_free", tuple(float(v) for v in phi))
        object.__setattr__(self, "theta", tuple(tuple(float(v) for v in row) for row in th))

    @cached_property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.phi_free), np.array(self.theta)

    def at(self, phi_free, spread) -> np.ndarray:
        """Rest angles (..., 3) in rad at free tip angle(s) ``phi_free`` (rad); ``spread`` (3,)
        sums to 1 and shares out the angle beyond the table's ends."""
        phi = finite_array("phi_free", phi_free)
        knots, th = self._arrays
        clamped = np.clip(phi, knots[0], knots[-1])
        out = np.stack([np.interp(clamped, knots, th[:, i]) for i in range(3)], axis=-1)
        return out + (phi - clamped)[..., None] * np.asarray(spread, dtype=float)

    def to_dict(self) -> dict:
        return {"phi_free": list(self.phi_free), "theta": [list(r) for r in self.theta]}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> RestTable:
        _keys(d, {"phi_free", "theta"}, where)
        return _wrap(where, lambda: cls(tuple(d["phi_free"]), tuple(tuple(r) for r in d["theta"])))


BRANCHES = ("push", "pull")


@dataclass(frozen=True)
class PRBParams:
    """PRB 3R link factors γ0..γ3 (sum 1) and normalised stiffnesses k_θ1..k_θ3.

    ``rest`` (optional): the free configuration per knob branch ("push", "pull"), a
    ``RestTable`` each. With it the actuation is the measured free shape, with the springs
    acting about it (``prb3r`` rest angles): the wire's friction moves the bend along the
    section as it is pulled, and puts it elsewhere on release than on push at the same tip
    angle, neither of which one tip moment reproduces. Without it (or for a branch it lacks)
    the actuation is a tip moment: Θ⁰_i = φ·(1/k_i)/Σ(1/k_j).

    ``drag`` (optional, s): the shift of the rest angles per unit of the free tip angle's rate
    Φ̇ (rad/s), Θ⁰ + Φ̇·drag. The wire slides through its lumen against a viscous drag, so while
    the knob pulls fast the wire's tension falls off along the section and the bend moves
    toward the base; releasing fast, toward the tip. The free tip angle is unchanged: the
    three values sum to 0. Absent: no rate dependence (the sweep's settled shapes)."""

    gamma: tuple[float, float, float, float]
    k_theta: tuple[float, float, float]
    rest: dict[str, RestTable] | None = None
    drag: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        # PRB3R's constructor is the one place these are validated
        prb3r.PRB3R(1.0, 1.0, self.gamma, self.k_theta)
        object.__setattr__(self, "gamma", tuple(float(v) for v in self.gamma))
        object.__setattr__(self, "k_theta", tuple(float(v) for v in self.k_theta))
        if self.rest is not None:
            if (not isinstance(self.rest, dict) or not self.rest
                    or not all(k in BRANCHES and isinstance(v, RestTable) for k, v in self.rest.items())):
                raise ValueError("rest must map 'push' and/or 'pull' to a RestTable")
            object.__setattr__(self, "rest", dict(self.rest))
        if self.drag is not None:
            drag = finite_array("drag", self.drag)
            if drag.shape != (3,):
                raise ValueError(f"drag must be three rest-angle shifts [d1, d2, d3] (s), got shape {drag.shape}")
            if abs(float(drag.sum())) > 1e-6 * max(1.0, float(np.abs(drag).max())):
                raise ValueError(f"drag must sum to 0 (the free tip angle is unchanged), got sum {drag.sum()!r}")
            object.__setattr__(self, "drag", tuple(float(v) for v in drag))

    @property
    def spread(self) -> np.ndarray:
        """Share of each joint in a tip moment's bend, (1/k_i)/Σ(1/k_j)."""
        c = 1.0 / np.asarray(self.k_theta)
        return c / c.sum()

    def rest_angles(self, phi_free, direction: str = "push") -> np.ndarray:
        """Rest angles Θ⁰ (..., 3) in rad of the free configuration with tip angle ``phi_free``
        (rad) on the knob's ``direction`` branch ("push" or "pull"): that branch's table, else
        the push table, else the tip-moment distribution."""
        if direction not in BRANCHES:
            raise ValueError(f"direction must be 'push' or 'pull', got {direction!r}")
        table = None if self.rest is None else self.rest.get(direction, self.rest.get("push"))
        if table is None:
            return finite_array("phi_free", phi_free)[..., None] * self.spread
        return table.at(phi_free, self.spread)

    def to_dict(self) -> dict:
        d = {"gamma": list(self.gamma), "k_theta": list(self.k_theta)}
        if self.rest is not None:
            d["rest"] = {k: v.to_dict() for k, v in self.rest.items()}
        if self.drag is not None:
            d["drag"] = list(self.drag)
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str) -> PRBParams:
        _keys(d, {"gamma", "k_theta"}, where, {"rest", "pull", "drag"})
        if "pull" in d:
            # files of the first calibrate command carried a pull-branch link set, which the
            # slave never read; the free configuration tables took its place
            warnings.warn(f"{where}.pull (a pull-branch link set of an earlier calibrate) is ignored: "
                          "recalibrate to get the free configuration tables (prb.rest)", stacklevel=2)
        rest = d.get("rest")
        if rest is not None:
            _keys(rest, set(), f"{where}.rest", set(BRANCHES))
            if not rest:
                raise ValueError(f"{where}.rest must name at least one branch or be null")
            rest = {k: RestTable.from_dict(v, f"{where}.rest.{k}") for k, v in rest.items()}
        drag = d.get("drag")
        return _wrap(where, lambda: cls(tuple(d["gamma"]), tuple(d["k_theta"]), rest,
                                        None if drag is None else tuple(drag)))


@dataclass(frozen=True)
class CurvatureReference:
    """Mean free-space curvature of the flexing section (1/m) against handle displacement (m)."""

    handle_m: tuple[float, ...]
    mean_curvature_per_m: tuple[float, ...]

    def __post_init__(self) -> None:
        h = finite_array("handle_m", self.handle_m)
        k = finite_array("mean_curvature_per_m", self.mean_curvature_per_m)
        if h.ndim != 1 or h.size < 2 or h.shape != k.shape:
            raise ValueError("handle_m and mean_curvature_per_m must be equal-length lists of >= 2 values")
        if np.any(np.diff(h) <= 0):
            raise ValueError("handle_m must be strictly increasing")
        object.__setattr__(self, "handle_m", tuple(float(v) for v in h))
        object.__setattr__(self, "mean_curvature_per_m", tuple(float(v) for v in k))

    def at(self, handle):
        """Reference curvature (1/m) at ``handle`` (m), linear interpolation, clamped at the ends."""
        return np.interp(finite_array("handle", handle), self.handle_m, self.mean_curvature_per_m)

    def to_dict(self) -> dict:
        return {"handle_m": list(self.handle_m), "mean_curvature_per_m": list(self.mean_curvature_per_m)}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> CurvatureReference:
        _keys(d, {"handle_m", "mean_curvature_per_m"}, where)
        return _wrap(where, lambda: cls(tuple(d["handle_m"]), tuple(d["mean_curvature_per_m"])))


@dataclass(frozen=True)
class ForceIndexModel:
    """Gaussian class model of the force index (chapter 5.4): one mean and standard
    deviation per label (scalars, or equal-length vectors for a multi-point index)."""

    labels: tuple[str, ...]
    means: tuple
    stds: tuple

    def __post_init__(self) -> None:
        if (not isinstance(self.labels, (list, tuple)) or len(self.labels) < 2
                or not all(isinstance(s, str) and s for s in self.labels)):
            raise ValueError("labels must be a list of >= 2 non-empty strings")
        if len(set(self.labels)) != len(self.labels):
            raise ValueError("labels must be unique")
        m = finite_array("means", self.means)
        s = finite_array("stds", self.stds)
        if m.shape[:1] != (len(self.labels),) or m.ndim > 2:
            raise ValueError(f"means must have one entry per label ({len(self.labels)}), got shape {m.shape}")
        if s.shape != m.shape:
            raise ValueError(f"stds must have the shape of means {m.shape}, got {s.shape}")
        if np.any(s <= 0):
            raise ValueError("stds must be > 0")
        object.__setattr__(self, "labels", tuple(self.labels))
        object.__setattr__(self, "means", _nested_tuple(m))
        object.__setattr__(self, "stds", _nested_tuple(s))

    def to_dict(self) -> dict:
        return {"labels": list(self.labels), "means": _nested_list(self.means), "stds": _nested_list(self.stds)}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> ForceIndexModel:
        _keys(d, {"labels", "means", "stds"}, where)
        return _wrap(where, lambda: cls(tuple(d["labels"]), d["means"], d["stds"]))


def _nested_tuple(a: np.ndarray):
    return tuple(float(v) for v in a) if a.ndim == 1 else tuple(tuple(float(v) for v in row) for row in a)


def _nested_list(t):
    return [list(v) if isinstance(v, tuple) else v for v in t]


@dataclass(frozen=True)
class TipComplianceModel:
    """The tip-compliance force index (``slave.vision.tip_compliance``): the compliances that map
    the tip force to the tip pose change between the free and the loaded frame — slip in the
    sheath (m/N), rotation in the sheath (rad/(N·m)), bending 1/EI (1/(N·m²)) — and the Gaussians
    of λ_C = |F̂| (N) per force range."""

    slip_m_per_n: float
    rotation_rad_per_nm: float
    bending_per_nm2: float
    ranges: ForceIndexModel

    def __post_init__(self) -> None:
        non_negative("slip_m_per_n", self.slip_m_per_n)
        non_negative("rotation_rad_per_nm", self.rotation_rad_per_nm)
        positive("bending_per_nm2", self.bending_per_nm2)
        if not isinstance(self.ranges, ForceIndexModel):
            raise ValueError("ranges must be a ForceIndexModel")

    def to_dict(self) -> dict:
        return {"slip_m_per_n": self.slip_m_per_n, "rotation_rad_per_nm": self.rotation_rad_per_nm,
                "bending_per_nm2": self.bending_per_nm2, "ranges": self.ranges.to_dict()}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> TipComplianceModel:
        _keys(d, {"slip_m_per_n", "rotation_rad_per_nm", "bending_per_nm2", "ranges"}, where)
        ranges = ForceIndexModel.from_dict(d["ranges"], f"{where}.ranges")
        return _wrap(where, lambda: cls(d["slip_m_per_n"], d["rotation_rad_per_nm"], d["bending_per_nm2"], ranges))


@dataclass(frozen=True)
class ResponseParams:
    """Handle → tip lag/creep response (see the module docstring): seconds and a share."""

    lag_s: float
    creep_frac: float
    creep_s: float
    dead_time_s: float = 0.0
    fit_rmse: float | None = None
    """Tip-angle RMSE of the fit, rad."""
    tip_lag_s: float = 0.0
    """First-order lag (s) of the tip angle behind the hysteresis map's output (the bend
    following the wire drive once the play is taken up); 0 in files written before it."""

    def __post_init__(self) -> None:
        for name in ("lag_s", "creep_s", "dead_time_s", "tip_lag_s"):
            non_negative(name, getattr(self, name))
        if not (isinstance(self.creep_frac, (int, float)) and 0.0 <= self.creep_frac < 1.0):
            raise ValueError(f"creep_frac must be in [0, 1), got {self.creep_frac!r}")
        if self.fit_rmse is not None:
            non_negative("fit_rmse", self.fit_rmse)

    def to_dict(self) -> dict:
        return {"lag_s": self.lag_s, "creep_frac": self.creep_frac, "creep_s": self.creep_s,
                "dead_time_s": self.dead_time_s, "fit_rmse": self.fit_rmse, "tip_lag_s": self.tip_lag_s}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> ResponseParams:
        _keys(d, {"lag_s", "creep_frac", "creep_s", "dead_time_s"}, where, {"fit_rmse", "tip_lag_s"})
        return _wrap(where, lambda: cls(float(d["lag_s"]), float(d["creep_frac"]), float(d["creep_s"]),
                                        float(d["dead_time_s"]),
                                        None if d.get("fit_rmse") is None else float(d["fit_rmse"]),
                                        float(d.get("tip_lag_s", 0.0))))


@dataclass(frozen=True)
class DelayTable:
    """Measured τ_d(f): frequencies (Hz, strictly increasing) and phase delays (s, ≥ 0)."""

    freqs_hz: tuple[float, ...]
    delays_s: tuple[float, ...]

    def __post_init__(self) -> None:
        f = finite_array("freqs_hz", self.freqs_hz)
        d = finite_array("delays_s", self.delays_s)
        if f.ndim != 1 or f.size < 1 or f.shape != d.shape:
            raise ValueError("freqs_hz and delays_s must be equal-length, non-empty lists")
        if np.any(f <= 0) or np.any(np.diff(f) <= 0):
            raise ValueError("freqs_hz must be positive and strictly increasing")
        if np.any(d < 0):
            raise ValueError("delays_s must be >= 0")
        object.__setattr__(self, "freqs_hz", tuple(float(v) for v in f))
        object.__setattr__(self, "delays_s", tuple(float(v) for v in d))

    def delay(self, freq_hz: float | None) -> float:
        """τ_d (s) at ``freq_hz`` (linear, held beyond the ends; the lowest-frequency delay when
        the frequency is unknown)."""
        if freq_hz is None or not np.isfinite(freq_hz):
            return self.delays_s[0]
        return float(np.interp(freq_hz, self.freqs_hz, self.delays_s))

    def to_dict(self) -> dict:
        return {"freqs_hz": list(self.freqs_hz), "delays_s": list(self.delays_s)}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> DelayTable:
        _keys(d, {"freqs_hz", "delays_s"}, where)
        return _wrap(where, lambda: cls(tuple(d["freqs_hz"]), tuple(d["delays_s"])))


@dataclass(frozen=True)
class FreeTipTable:
    """The free tip's position (x, y in m, camera view) against its angle (rad, increasing)
    on the push branch of the free-space sweep."""

    phi_free: tuple[float, ...]
    x: tuple[float, ...]
    y: tuple[float, ...]

    def __post_init__(self) -> None:
        phi = finite_array("phi_free", self.phi_free)
        x = finite_array("x", self.x)
        y = finite_array("y", self.y)
        if phi.ndim != 1 or phi.size < 2 or x.shape != phi.shape or y.shape != phi.shape:
            raise ValueError("phi_free, x and y must be equal-length lists of >= 2 values")
        if np.any(np.diff(phi) <= 0):
            raise ValueError("phi_free must be strictly increasing")
        for name, v in (("phi_free", phi), ("x", x), ("y", y)):
            object.__setattr__(self, name, tuple(float(a) for a in v))

    def along(self, phi_free, direction: float):
        """Free tip position (m) along the unit vector at ``direction`` (rad) at the free angle(s)
        ``phi_free`` (rad): linear between rows, extended linearly beyond the ends."""
        phi = np.asarray(self.phi_free)
        p = np.cos(direction) * np.asarray(self.x) + np.sin(direction) * np.asarray(self.y)
        q = np.asarray(phi_free, dtype=float)
        out = np.interp(q, phi, p)
        lo_slope = (p[1] - p[0]) / (phi[1] - phi[0])
        hi_slope = (p[-1] - p[-2]) / (phi[-1] - phi[-2])
        out = out + np.where(q < phi[0], (q - phi[0]) * lo_slope, 0.0) + np.where(q > phi[-1], (q - phi[-1]) * hi_slope, 0.0)
        return float(out) if out.ndim == 0 else out

    def to_dict(self) -> dict:
        return {"phi_free": list(self.phi_free), "x": list(self.x), "y": list(self.y)}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> FreeTipTable:
        _keys(d, {"phi_free", "x", "y"}, where)
        return _wrap(where, lambda: cls(tuple(d["phi_free"]), tuple(d["x"]), tuple(d["y"])))


@dataclass(frozen=True)
class Calibration:
    """Everything the slave needs to know about one catheter."""

    catheter_id: str
    geometry: Geometry
    ei: float
    """Flexural rigidity of the flexing section, N·m²."""
    prb: PRBParams
    handle_map: HysteresisMap
    strain: dict[str, StrainFiber] | None = None
    """Optical strain-sensor maps per fibre ("top", "bottom"), eqs 4.1/4.2."""
    free_curvature_ref: CurvatureReference | None = None
    force_index: ForceIndexModel | None = None
    tip_compliance: TipComplianceModel | None = None
    """Compliances and range Gaussians of the tip-compliance force index."""
    response: ResponseParams | None = None
    """Handle → tip lag/creep response (None: a version-1 file)."""
    delay: DelayTable | None = None
    """Measured free-space τ_d(f) (None: a version-1 file)."""
    wall_friction: float | None = None
    """Coulomb friction coefficient μ of the tip on the tissue (None: a version-1 file)."""
    free_tip: FreeTipTable | None = None
    """Push-branch free tip position against its angle (None: a version-1 file)."""
    force_gain: float = 1.0
    """Factor on the PRB's sensorless force fitted on the sliding presses (1: none fitted)."""
    source: str = ""
    """Free text: where the numbers came from."""
    version: int = field(default=SCHEMA_VERSION)

    def __post_init__(self) -> None:
        if not isinstance(self.catheter_id, str) or not self.catheter_id:
            raise ValueError("catheter_id must be a non-empty string")
        for name, typ in (("geometry", Geometry), ("prb", PRBParams), ("handle_map", HysteresisMap)):
            if not isinstance(getattr(self, name), typ):
                raise ValueError(f"{name} must be a {typ.__name__}")
        positive("ei", self.ei)
        if self.strain is not None:
            if not isinstance(self.strain, dict) or not self.strain or \
                    not all(k in ("top", "bottom") and isinstance(v, StrainFiber) for k, v in self.strain.items()):
                raise ValueError("strain must map 'top'/'bottom' to StrainFiber")
        if self.free_curvature_ref is not None and not isinstance(self.free_curvature_ref, CurvatureReference):
            raise ValueError("free_curvature_ref must be a CurvatureReference")
        if self.force_index is not None and not isinstance(self.force_index, ForceIndexModel):
            raise ValueError("force_index must be a ForceIndexModel")
        if self.tip_compliance is not None and not isinstance(self.tip_compliance, TipComplianceModel):
            raise ValueError("tip_compliance must be a TipComplianceModel")
        for name, typ in (("response", ResponseParams), ("delay", DelayTable), ("free_tip", FreeTipTable)):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), typ):
                raise ValueError(f"{name} must be a {typ.__name__}")
        if self.wall_friction is not None:
            non_negative("wall_friction", self.wall_friction)
        _force_gain(self.force_gain, "force_gain")
        if self.version not in READABLE_VERSIONS:
            raise ValueError(f"version: unsupported calibration version {self.version!r} "
                             f"(this code reads {', '.join(map(str, READABLE_VERSIONS))})")

    @property
    def missing(self) -> tuple[str, ...]:
        """The version-2 sections this calibration lacks (empty for a complete file)."""
        return tuple(k for k in V2_SECTIONS if getattr(self, k) is None)

    @cached_property
    def model(self) -> prb3r.PRB3R:
        """The PRB 3R model of this catheter (rigid tip included)."""
        return prb3r.PRB3R(self.geometry.flex_length, self.ei, self.prb.gamma, self.prb.k_theta,
                           rigid_tip=self.geometry.tip_length)

    def rest_angles(self, phi_free, direction: str = "push") -> np.ndarray:
        """PRB rest angles (..., 3) in rad of the free shape with tip angle ``phi_free`` (rad)
        on the knob's ``direction`` branch (``PRBParams.rest_angles``): the actuation input
        of ``model`` (``forward(fx, fy, rest=...)``)."""
        return self.prb.rest_angles(phi_free, direction)

    def free_angle(self, handle, direction="push"):
        """Free-space tip angle (rad) at handle displacement ``handle`` (m)."""
        return self.handle_map.angle(handle, direction)

    def to_dict(self) -> dict:
        return {
            "version": self.version,
            "catheter_id": self.catheter_id,
            "source": self.source,
            "geometry": self.geometry.to_dict(),
            "ei": self.ei,
            "prb": self.prb.to_dict(),
            "handle_map": self.handle_map.to_dict(),
            "strain": None if self.strain is None else {k: v.to_dict() for k, v in self.strain.items()},
            "free_curvature_ref": None if self.free_curvature_ref is None else self.free_curvature_ref.to_dict(),
            "force_index": None if self.force_index is None else self.force_index.to_dict(),
            "tip_compliance": None if self.tip_compliance is None else self.tip_compliance.to_dict(),
            "response": None if self.response is None else self.response.to_dict(),
            "delay": None if self.delay is None else self.delay.to_dict(),
            "wall_friction": self.wall_friction,
            "free_tip": None if self.free_tip is None else self.free_tip.to_dict(),
            "force_gain": self.force_gain,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Calibration:
        if not isinstance(d, dict):
            raise ValueError(f"{_ROOT} must be an object, got {type(d).__name__}")
        version = d.get("version")
        if version not in READABLE_VERSIONS or isinstance(version, bool):
            raise ValueError(f"{_ROOT}.version: unsupported version {version!r} "
                             f"(this code reads {', '.join(map(str, READABLE_VERSIONS))})")
        required = {"version", "catheter_id", "geometry", "ei", "prb", "handle_map"}
        optional = {"source", "strain", "free_curvature_ref", "force_index", "tip_compliance", "force_gain"}
        if version == SCHEMA_VERSION:
            required |= set(V2_SECTIONS)
        _keys(d, required, _ROOT, optional | set(V2_SECTIONS))
        if version < SCHEMA_VERSION:
            warnings.warn(f"{_ROOT}: a version-{version} file has no {', '.join(V2_SECTIONS)}; the slave runs "
                          "without them (no lag/creep response, no friction, no position channel of contact "
                          "detection): recalibrate with `catheter-slave calibrate SESSION -o FILE`", stacklevel=2)
        if not isinstance(d["catheter_id"], str) or not d["catheter_id"]:
            raise ValueError(f"{_ROOT}.catheter_id must be a non-empty string")
        if not isinstance(d.get("source", ""), str):
            raise ValueError(f"{_ROOT}.source must be a string")
        ei = _wrap(f"{_ROOT}.ei", positive, "ei", d["ei"])
        strain = d.get("strain")
        if strain is not None:
            _keys(strain, set(), f"{_ROOT}.strain", {"top", "bottom"})
            if not strain:
                raise ValueError(f"{_ROOT}.strain must name at least one fibre or be null")
            strain = {k: StrainFiber.from_dict(v, f"{_ROOT}.strain.{k}") for k, v in strain.items()}
        fcr = d.get("free_curvature_ref")
        fi = d.get("force_index")
        tcm = d.get("tip_compliance")
        resp, delay, free_tip, mu = (d.get(k) for k in ("response", "delay", "free_tip", "wall_friction"))
        if mu is not None:
            mu = _wrap(f"{_ROOT}.wall_friction", non_negative, "wall_friction", mu)
        gain = _force_gain(d.get("force_gain", 1.0), f"{_ROOT}.force_gain")
        return cls(
            catheter_id=d["catheter_id"],
            geometry=Geometry.from_dict(d["geometry"], f"{_ROOT}.geometry"),
            ei=ei,
            prb=PRBParams.from_dict(d["prb"], f"{_ROOT}.prb"),
            handle_map=HysteresisMap.from_dict(d["handle_map"], f"{_ROOT}.handle_map"),
            strain=strain,
            free_curvature_ref=None if fcr is None else CurvatureReference.from_dict(fcr, f"{_ROOT}.free_curvature_ref"),
            force_index=None if fi is None else ForceIndexModel.from_dict(fi, f"{_ROOT}.force_index"),
            tip_compliance=None if tcm is None else TipComplianceModel.from_dict(tcm, f"{_ROOT}.tip_compliance"),
            response=None if resp is None else ResponseParams.from_dict(resp, f"{_ROOT}.response"),
            delay=None if delay is None else DelayTable.from_dict(delay, f"{_ROOT}.delay"),
            wall_friction=None if mu is None else float(mu),
            free_tip=None if free_tip is None else FreeTipTable.from_dict(free_tip, f"{_ROOT}.free_tip"),
            force_gain=gain,
            source=d.get("source", ""),
            version=int(version),
        )


def to_json(cal: Calibration) -> str:
    """The calibration as a JSON document (NaN/inf refused)."""
    return json.dumps(cal.to_dict(), indent=2, allow_nan=False) + "\n"


def from_json(text: str) -> Calibration:
    """Parse and validate a calibration JSON document."""
    try:
        data = json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{_ROOT}: not valid JSON ({exc})") from None
    return Calibration.from_dict(data)


def _refuse_constant(name: str):
    raise ValueError(f"{_ROOT}: {name} is not allowed in a calibration file")


def load_calibration(path: str | os.PathLike) -> Calibration:
    """Read and validate the calibration file at ``path``."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{p}: not a UTF-8 text file") from None
    try:
        return from_json(text)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def save_calibration(cal: Calibration, path: str | os.PathLike) -> None:
    """Write ``cal`` to ``path`` atomically (a reader never sees half a file)."""
    if not isinstance(cal, Calibration):
        raise ValueError(f"cal must be a Calibration, got {type(cal).__name__}")
    text = to_json(cal)
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent if str(p.parent) else ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def default_calibration(catheter_id: str = "cath0") -> Calibration:
    """A 7-Fr catheter as described in the thesis: 65 mm flexing section plus a 15 mm rigid
    ablation tip (ch. 5), EI ≈ 5.9e-4 N·m², and eq 3.12 for both handle directions.

    The PRB parameters are what ``prb3r.optimize(..., objective="force")`` returns on
    exact-elastica samples of that uniform beam (free angles 20-115°, forces 0-44 gf along
    -y, -x and the tip normal; see tests/test_models_prb3r_elastica.py). A starting point; a file fitted to the real device (or the
    simulator) should replace it."""
    return Calibration(
        catheter_id=catheter_id,
        geometry=Geometry(flex_length=0.065, tip_length=0.015, diameter=7.0 / 3.0 * 1e-3),
        ei=5.9e-4,
        prb=PRBParams(gamma=(0.05, 0.4, 0.45, 0.1), k_theta=(4.2770, 2.1872, 3.2364)),
        handle_map=HysteresisMap.single(HandleAngleMap.thesis_example()),
        source="thesis geometry (ch. 5) and eq 3.12; PRB fitted to the exact elastica of a uniform beam",
    )


__all__ = ["SCHEMA_VERSION", "READABLE_VERSIONS", "V2_SECTIONS", "Geometry", "RestTable", "PRBParams",
           "CurvatureReference", "ForceIndexModel", "TipComplianceModel", "ResponseParams", "DelayTable",
           "FreeTipTable",
           "Calibration", "load_calibration", "save_calibration", "default_calibration",
           "to_json", "from_json"]
