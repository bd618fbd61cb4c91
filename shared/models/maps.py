"""Fitted maps between actuation, sensors and the free-space tip angle (thesis §3.5.3.1, §4.3).

* ``HandleAngleMap`` — handle displacement → free-space tip angle in the power form of
  eq 3.12, φ(d) = a·((d + d0)/d0)^b + c (with d0 = 1 mm this is a·(d_mm + 1)^b + c), and its
  inverse. ``HysteresisMap`` holds one such branch for pushing and one for pulling the knob
  and a play operator for the angle between them.
* ``VoltageAngleMap`` — optical strain sensor voltage → tip angle, linear (eq 4.1).
* ``HandleVoltageMap`` — handle displacement → sensor voltage, cubic (eq 4.2).

Everything is fitted from data with scipy and carries a ``FitReport``. SI units: handle in m,
angles in rad, voltages in V. The thesis' constants are examples (``thesis_example``), not
defaults baked into the code.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import cached_property

import numpy as np
from scipy import linalg, optimize, stats

from shared.models._check import finite_array, finite_scalar, positive

PUSH = "push"
PULL = "pull"
DIRECTIONS = (PUSH, PULL)


@dataclass(frozen=True)
class FitReport:
    """Goodness of fit, residuals in the units of the fitted output."""

    n: int
    r2: float
    rmse: float
    max_abs: float

    @classmethod
    def of(cls, y, y_hat) -> FitReport:
        y = np.asarray(y, dtype=float)
        res = y - np.asarray(y_hat, dtype=float)
        ss_res = float(np.sum(res ** 2))
        ss_tot = float(np.sum((y - y.mean()) ** 2))
        r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else 0.0)
        return cls(n=int(y.size), r2=r2, rmse=math.sqrt(ss_res / y.size), max_abs=float(np.max(np.abs(res))))

    @classmethod
    def from_dict(cls, d: dict, where: str = "fit") -> FitReport:
        _keys(d, {"n", "r2", "rmse", "max_abs"}, where)
        return cls(n=int(d["n"]), r2=float(d["r2"]), rmse=float(d["rmse"]), max_abs=float(d["max_abs"]))


def _keys(d, required: set, where: str, optional: set = frozenset()) -> None:
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be an object, got {type(d).__name__}")
    missing = required - d.keys()
    if missing:
        raise ValueError(f"{where}: missing {', '.join(sorted(missing))}")
    extra = d.keys() - required - optional
    if extra:
        raise ValueError(f"{where}: unknown {', '.join(sorted(extra))}")


def _pair(name: str, value) -> tuple[float, float]:
    arr = finite_array(name, value)
    if arr.shape != (2,) or not arr[0] < arr[1]:
        raise ValueError(f"{name} must be [lo, hi] with lo < hi, got {value!r}")
    return float(arr[0]), float(arr[1])


def _xy(xname: str, x, yname: str, y, min_n: int) -> tuple[np.ndarray, np.ndarray]:
    xa = finite_array(xname, x).ravel()
    ya = finite_array(yname, y).ravel()
    if xa.shape != ya.shape:
        raise ValueError(f"{xname} and {yname} must have the same length, got {xa.size} and {ya.size}")
    if xa.size < min_n:
        raise ValueError(f"{xname}: need at least {min_n} samples, got {xa.size}")
    return xa, ya


# ------------------------------------------------------------------ handle → angle (eq 3.12)
@dataclass(frozen=True)
class HandleAngleMap:
    """φ(d) = a·((d + d0)/d0)^b + c, eq 3.12 form. a, c in rad, b dimensionless, d and d0 in m.
    ``handle_range`` (m) is where the map was fitted and where ``inverse`` answers."""

    a: float
    b: float
    c: float
    d0: float = 1e-3
    handle_range: tuple[float, float] = (0.0, 0.021)
    report: FitReport | None = None
    """Goodness of fit when the map came from ``fit``."""

    def __post_init__(self) -> None:
        finite_scalar("a", self.a)
        finite_scalar("b", self.b)
        finite_scalar("c", self.c)
        positive("d0", self.d0)
        lo, hi = _pair("handle_range", self.handle_range)
        if lo <= -self.d0:
            raise ValueError(f"handle_range must stay above -d0 = {-self.d0:g} m, got {lo:g}")
        if self.a == 0.0 or self.b == 0.0:
            raise ValueError("a and b must be non-zero: the map must be invertible")
        object.__setattr__(self, "handle_range", (lo, hi))

    def angle(self, handle):
        """Free-space tip angle (rad) at handle displacement ``handle`` (m); broadcasts."""
        d = finite_scalar("handle", handle) if np.ndim(handle) == 0 else finite_array("handle", handle)
        u = (d + self.d0) / self.d0
        if np.any(u <= 0):
            raise ValueError(f"handle must be > -d0 = {-self.d0:g} m")
        return self.a * u ** self.b + self.c                                        # eq 3.12

    def slope(self, handle):
        """dφ/dd (rad/m)."""
        d = finite_array("handle", handle)
        u = (d + self.d0) / self.d0
        return self.a * self.b * u ** (self.b - 1.0) / self.d0

    @cached_property
    def angle_range(self) -> tuple[float, float]:
        """Angles (rad) spanned over ``handle_range`` (computed once: the map is frozen)."""
        ends = [float(self.angle(v)) for v in self.handle_range]
        return min(ends), max(ends)

    def inverse(self, phi, clip: bool = False):
        """Handle displacement (m) that gives free-space angle ``phi`` (rad). Outside the
        fitted angle range raises ValueError naming ``phi`` unless ``clip`` is set, which
        clamps to ``handle_range``."""
        lo, hi = self.angle_range
        if type(phi) is float and math.isfinite(phi) and (clip or lo <= phi <= hi):
            # one angle, in range: the same arithmetic in Python floats (the loop's hot path)
            p = min(max(phi, lo), hi) if clip else phi
            u = max((p - self.c) / self.a, 0.0)
            h_lo, h_hi = self.handle_range
            return min(max(self.d0 * u ** (1.0 / self.b) - self.d0, h_lo), h_hi)
        p = finite_scalar("phi", phi) if np.ndim(phi) == 0 else finite_array("phi", phi)
        tol = 1e-12 * max(1.0, abs(hi))
        if clip:
            p = np.clip(p, lo, hi)
        elif np.any(p < lo - tol) or np.any(p > hi + tol):
            bad = np.asarray(p)[(np.asarray(p) < lo - tol) | (np.asarray(p) > hi + tol)].ravel()[0]
            raise ValueError(f"phi: {math.degrees(bad):.4g} deg is outside the map's range "
                             f"[{math.degrees(lo):.4g}, {math.degrees(hi):.4g}] deg")
        u = np.clip((p - self.c) / self.a, 0.0, None)
        d = self.d0 * u ** (1.0 / self.b) - self.d0
        d = np.clip(d, *self.handle_range)
        return float(d) if np.ndim(d) == 0 else d

    @classmethod
    def fit(cls, handle, angle, d0: float = 1e-3, b_bounds: tuple[float, float] = (0.05, 10.0)
                 ) -> HandleAngleMap:
        """Least-squares fit of (a, b, c) to samples ``handle`` (m) → ``angle`` (rad).

        For a fixed exponent b the model is linear in (a, c), so b is found by a bounded
        scalar search over the linear least-squares misfit and the three parameters are then
        polished together by ``scipy.optimize.curve_fit``."""
        d, phi = _xy("handle", handle, "angle", angle, 4)
        d0 = positive("d0", d0)
        if np.ptp(d) <= 0:
            raise ValueError("handle: samples must span more than one displacement")
        if np.any(d <= -d0):
            raise ValueError(f"handle must be > -d0 = {-d0:g} m")
        u = (d + d0) / d0

        def linear_ac(b):
            basis = np.column_stack([u ** b, np.ones_like(u)])
            coef, *_ = linalg.lstsq(basis, phi)
            return coef, float(np.sum((basis @ coef - phi) ** 2))

        res = optimize.minimize_scalar(lambda b: linear_ac(b)[1], bounds=b_bounds, method="bounded",
                                       options={"xatol": 1e-10})
        b = float(res.x)
        (a, c), _ = linear_ac(b)

        def model(x, a_, b_, c_):
            return a_ * x ** b_ + c_

        try:
            (a, b, c), _ = optimize.curve_fit(model, u, phi, p0=(a, b, c), maxfev=5000)
        except (RuntimeError, optimize.OptimizeWarning):
            pass                                     # keep the variable-projection solution
        hr = (float(d.min()), float(d.max()))
        report = FitReport.of(phi, model(u, a, b, c))
        return cls(a=float(a), b=float(b), c=float(c), d0=d0, handle_range=hr, report=report)

    @classmethod
    def thesis_example(cls) -> HandleAngleMap:
        """Eq 3.12's published constants (φ_deg = 0.0144·(d_mm + 1)^3.535 + 1.256), in SI,
        over the chapter-6 knob range 0-21 mm."""
        return cls(a=math.radians(0.0144), b=3.535, c=math.radians(1.256), d0=1e-3,
                   handle_range=(0.0, 0.021))

    def to_dict(self) -> dict:
        d = {"a": self.a, "b": self.b, "c": self.c, "d0": self.d0,
             "handle_range": list(self.handle_range)}
        if self.report is not None:
            d["fit"] = asdict(self.report)
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "handle_map") -> HandleAngleMap:
        _keys(d, {"a", "b", "c", "d0", "handle_range"}, where, {"fit"})
        try:
            fit = FitReport.from_dict(d["fit"], f"{where}.fit") if d.get("fit") is not None else None
            return cls(a=d["a"], b=d["b"], c=d["c"], d0=d["d0"], handle_range=tuple(d["handle_range"]), report=fit)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None


def _direction_mask(direction) -> np.ndarray | bool:
    """True where ``direction`` means push. Accepts "push"/"pull" or +1/-1 (sign of the
    handle velocity), scalars or arrays."""
    if type(direction) is int and direction != 0:  # the common scalar cases, kept cheap
        return direction > 0
    if type(direction) is str and direction in DIRECTIONS:
        return direction == PUSH
    arr = np.asarray(direction)
    if arr.dtype.kind in "US":
        bad = ~np.isin(arr, DIRECTIONS)
        if np.any(bad):
            raise ValueError(f"direction must be 'push' or 'pull', got {arr[bad].ravel()[0]!r}")
        out = arr == PUSH
    elif arr.dtype.kind in "iuf":
        if not np.all(np.isfinite(arr)) or np.any(arr == 0):
            raise ValueError("direction must be 'push'/'pull' or a non-zero sign (+1 push, -1 pull)")
        out = arr > 0
    else:
        raise ValueError(f"direction must be 'push'/'pull' or a sign, got {direction!r}")
    return bool(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class HysteresisMap:
    """Handle → free-space angle with a branch for pushing and one for pulling the knob.

    Between the branches the angle follows a play operator (``step``): on reversal the tip
    holds its angle until the handle has moved far enough to reach the other branch."""

    push: HandleAngleMap
    pull: HandleAngleMap

    def __post_init__(self) -> None:
        for name in DIRECTIONS:
            if not isinstance(getattr(self, name), HandleAngleMap):
                raise ValueError(f"{name} must be a HandleAngleMap")

    @classmethod
    def single(cls, branch: HandleAngleMap) -> HysteresisMap:
        """No hysteresis: the same branch both ways."""
        return cls(push=branch, pull=branch)

    @property
    def handle_range(self) -> tuple[float, float]:
        lo = max(self.push.handle_range[0], self.pull.handle_range[0])
        hi = min(self.push.handle_range[1], self.pull.handle_range[1])
        return lo, hi

    def angle(self, handle, direction):
        """Angle (rad) on the branch of ``direction`` ("push"/"pull" or ±1)."""
        is_push = _direction_mask(direction)
        if isinstance(is_push, bool):
            return (self.push if is_push else self.pull).angle(handle)
        return np.where(is_push, self.push.angle(handle), self.pull.angle(handle))

    def inverse(self, phi, direction, clip: bool = False):
        """Handle (m) giving ``phi`` (rad) on the branch of ``direction``."""
        is_push = _direction_mask(direction)
        if isinstance(is_push, bool):
            return (self.push if is_push else self.pull).inverse(phi, clip)
        p = finite_array("phi", phi)
        out = np.empty(np.broadcast(p, is_push).shape)
        p, is_push = np.broadcast_arrays(p, is_push)
        if np.any(is_push):
            out[is_push] = self.push.inverse(p[is_push], clip)
        if np.any(~is_push):
            out[~is_push] = self.pull.inverse(p[~is_push], clip)
        return out

    def envelope(self, handle) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) branch angles (rad) at ``handle`` (m)."""
        a, b = self.push.angle(handle), self.pull.angle(handle)
        return np.minimum(a, b), np.maximum(a, b)

    def step(self, handle, phi_prev):
        """Play operator: the free-space angle (rad) after moving to ``handle`` (m) from a
        state whose angle was ``phi_prev`` (rad) — unchanged while it lies between the
        branches, dragged along by whichever branch it meets. This is the lagging hysteresis
        of a friction-loaded pull wire: the push branch lies below the pull branch."""
        lo, hi = self.envelope(handle)
        out = np.clip(finite_array("phi_prev", phi_prev), lo, hi)
        return float(out) if np.ndim(out) == 0 else out

    def width(self, n: int = 101) -> float:
        """Largest angle gap (rad) between the branches over the common handle range."""
        d = np.linspace(*self.handle_range, n)
        return float(np.max(np.abs(self.push.angle(d) - self.pull.angle(d))))

    @classmethod
    def fit(cls, handle, angle, direction, d0: float = 1e-3) -> HysteresisMap:
        """Fit one eq 3.12 branch to the push samples and one to the pull samples."""
        d, phi = _xy("handle", handle, "angle", angle, 4)
        is_push = np.broadcast_to(_direction_mask(np.asarray(direction).ravel()), d.shape)
        if is_push.sum() < 4 or (~is_push).sum() < 4:
            raise ValueError("direction: need at least 4 push and 4 pull samples")
        return cls(push=HandleAngleMap.fit(d[is_push], phi[is_push], d0),
                   pull=HandleAngleMap.fit(d[~is_push], phi[~is_push], d0))

    def to_dict(self) -> dict:
        return {PUSH: self.push.to_dict(), PULL: self.pull.to_dict()}

    @classmethod
    def from_dict(cls, d: dict, where: str = "handle_map") -> HysteresisMap:
        _keys(d, set(DIRECTIONS), where)
        return cls(push=HandleAngleMap.from_dict(d[PUSH], f"{where}.push"),
                   pull=HandleAngleMap.from_dict(d[PULL], f"{where}.pull"))


# ------------------------------------------------------------- strain sensor (eqs 4.1, 4.2)
@dataclass(frozen=True)
class VoltageAngleMap:
    """Tip angle φ(v) = slope·v + offset (rad, V), eq 4.1."""

    slope: float
    offset: float
    report: FitReport | None = None
    """Goodness of fit when the map came from ``fit``."""

    def __post_init__(self) -> None:
        if finite_scalar("slope", self.slope) == 0.0:
            raise ValueError("slope must be non-zero: the map must be invertible")
        finite_scalar("offset", self.offset)

    def angle(self, voltage):
        """Tip angle (rad) for sensor ``voltage`` (V)."""
        v = finite_scalar("voltage", voltage) if np.ndim(voltage) == 0 else finite_array("voltage", voltage)
        return self.slope * v + self.offset                                          # eq 4.1

    def voltage(self, phi):
        """Sensor voltage (V) for tip angle ``phi`` (rad)."""
        p = finite_scalar("phi", phi) if np.ndim(phi) == 0 else finite_array("phi", phi)
        return (p - self.offset) / self.slope

    @classmethod
    def fit(cls, voltage, angle) -> VoltageAngleMap:
        v, phi = _xy("voltage", voltage, "angle", angle, 3)
        if np.ptp(v) <= 0:
            raise ValueError("voltage: samples must span more than one value")
        reg = stats.linregress(v, phi)
        return cls(slope=float(reg.slope), offset=float(reg.intercept),
                   report=FitReport.of(phi, reg.slope * v + reg.intercept))

    @classmethod
    def thesis_example(cls, fiber: str = "top") -> VoltageAngleMap:
        """Eq 4.1 constants (φ_deg = m·v + q) for the ``top`` or ``bottom`` fibre, in rad."""
        table = {"top": (-36.12, 136.7), "bottom": (-77.61, 275.5)}
        if fiber not in table:
            raise ValueError(f"fiber must be 'top' or 'bottom', got {fiber!r}")
        m, q = table[fiber]
        return cls(slope=math.radians(m), offset=math.radians(q))

    def to_dict(self) -> dict:
        d = {"slope": self.slope, "offset": self.offset}
        if self.report is not None:
            d["fit"] = asdict(self.report)
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str) -> VoltageAngleMap:
        _keys(d, {"slope", "offset"}, where, {"fit"})
        try:
            fit = FitReport.from_dict(d["fit"], f"{where}.fit") if d.get("fit") is not None else None
            return cls(slope=d["slope"], offset=d["offset"], report=fit)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class HandleVoltageMap:
    """Sensor voltage v(d) = Σ coeffs[i]·(d/d_unit)^i, a cubic in eq 4.2 (V, m). Coefficients
    are lowest order first; ``d_unit`` (m) keeps them well scaled (1 mm, as in the thesis)."""

    coeffs: tuple[float, ...]
    d_unit: float = 1e-3
    handle_range: tuple[float, float] = (0.0, 0.021)
    report: FitReport | None = None
    """Goodness of fit when the map came from ``fit``."""

    def __post_init__(self) -> None:
        c = finite_array("coeffs", self.coeffs)
        if c.ndim != 1 or c.size < 2:
            raise ValueError("coeffs must list at least 2 polynomial coefficients")
        positive("d_unit", self.d_unit)
        object.__setattr__(self, "coeffs", tuple(float(v) for v in c))
        object.__setattr__(self, "handle_range", _pair("handle_range", self.handle_range))

    def voltage(self, handle):
        """Sensor voltage (V) at handle displacement ``handle`` (m)."""
        d = finite_scalar("handle", handle) if np.ndim(handle) == 0 else finite_array("handle", handle)
        return np.polynomial.polynomial.polyval(d / self.d_unit, self.coeffs)        # eq 4.2

    def handle(self, voltage, n_grid: int = 4001):
        """Handle (m) giving ``voltage`` (V), on ``handle_range``. Raises ValueError if the
        cubic is not monotonic there (the voltage would be ambiguous) or ``voltage`` is
        outside the voltages the range spans."""
        v = finite_array("voltage", voltage)
        d = np.linspace(*self.handle_range, n_grid)
        vd = self.voltage(d)
        dv = np.diff(vd)
        if not (np.all(dv > 0) or np.all(dv < 0)):
            raise ValueError("handle_range: voltage is not monotonic in the handle there; "
                             "narrow the range before inverting")
        if dv[0] < 0:
            d, vd = d[::-1], vd[::-1]
        if np.any(v < vd[0] - 1e-12) or np.any(v > vd[-1] + 1e-12):
            raise ValueError(f"voltage outside [{vd[0]:.6g}, {vd[-1]:.6g}] V spanned by handle_range")
        # cubic interpolation of the inverse, refined by Newton on the polynomial
        x = np.interp(v, vd, d) / self.d_unit
        der = np.polynomial.polynomial.polyder(self.coeffs)
        for _ in range(4):
            x = x - (np.polynomial.polynomial.polyval(x, self.coeffs) - v) / np.polynomial.polynomial.polyval(x, der)
        out = x * self.d_unit
        return float(out) if np.ndim(out) == 0 else out

    @classmethod
    def fit(cls, handle, voltage, degree: int = 3, d_unit: float = 1e-3) -> HandleVoltageMap:
        d, v = _xy("handle", handle, "voltage", voltage, degree + 2)
        if not (isinstance(degree, int) and degree >= 1):
            raise ValueError(f"degree must be an int >= 1, got {degree!r}")
        x = d / positive("d_unit", d_unit)
        basis = np.vander(x, degree + 1, increasing=True)
        coef, *_ = linalg.lstsq(basis, v)
        return cls(coeffs=tuple(float(c) for c in coef), d_unit=d_unit,
                   handle_range=(float(d.min()), float(d.max())), report=FitReport.of(v, basis @ coef))

    @classmethod
    def thesis_example(cls, fiber: str = "top") -> HandleVoltageMap:
        """Eq 4.2 constants for the ``top`` or ``bottom`` fibre (d in mm in the thesis)."""
        table = {"top": (-0.002618, 0.006711, 0.007023, 3.685),
                 "bottom": (-0.001666, 0.009509, -0.01346, 3.481)}
        if fiber not in table:
            raise ValueError(f"fiber must be 'top' or 'bottom', got {fiber!r}")
        return cls(coeffs=tuple(reversed(table[fiber])), d_unit=1e-3, handle_range=(0.0, 0.015))

    def to_dict(self) -> dict:
        d = {"coeffs": list(self.coeffs), "d_unit": self.d_unit, "handle_range": list(self.handle_range)}
        if self.report is not None:
            d["fit"] = asdict(self.report)
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str) -> HandleVoltageMap:
        _keys(d, {"coeffs", "d_unit", "handle_range"}, where, {"fit"})
        try:
            fit = FitReport.from_dict(d["fit"], f"{where}.fit") if d.get("fit") is not None else None
            return cls(coeffs=tuple(d["coeffs"]), d_unit=d["d_unit"], handle_range=tuple(d["handle_range"]), report=fit)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class StrainFiber:
    """One receiving fibre of the optical strain sensor: angle of voltage and voltage of handle."""

    angle_of_voltage: VoltageAngleMap
    voltage_of_handle: HandleVoltageMap | None = None

    def to_dict(self) -> dict:
        return {"angle_of_voltage": self.angle_of_voltage.to_dict(),
                "voltage_of_handle": None if self.voltage_of_handle is None else self.voltage_of_handle.to_dict()}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> StrainFiber:
        _keys(d, {"angle_of_voltage"}, where, {"voltage_of_handle"})
        voh = d.get("voltage_of_handle")
        return cls(angle_of_voltage=VoltageAngleMap.from_dict(d["angle_of_voltage"], f"{where}.angle_of_voltage"),
                   voltage_of_handle=None if voh is None else HandleVoltageMap.from_dict(voh, f"{where}.voltage_of_handle"))


__all__ = ["FitReport", "HandleAngleMap", "HysteresisMap", "VoltageAngleMap", "HandleVoltageMap",
           "StrainFiber", "PUSH", "PULL"]
