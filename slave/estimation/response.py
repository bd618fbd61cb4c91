"""Handle→tip dynamics: how the free-space tip follows the knob in time (thesis §6.3.2).

The tip lags the handle (Table 6.1's τ_d) and, for a viscoelastic shaft and pull wire,
part of the bending only arrives slowly. The slave models the *effective* handle that the
static hysteresis map sees as a linear, unit-DC-gain response of the knob displacement d:

    y' = (d − y)/T_lag,   z' = (y − z)/T_creep,   d_eff = (1 − β)·y + β·z

(β = 0 gives a plain first-order lag), delayed by a dead time; the tip angle then follows the
map's output φ_map with a first-order lag of its own, φ' = (φ_map − φ)/T_tip: the bend taking
up the wire's drive once the play is crossed. The order matters: the play sits between the
two lags, so that a reversal inside the play moves nothing, whatever the lags.
``HandleResponse.fit`` identifies (T_lag, β, T_creep, dead time, T_tip) from a free-space
record (handle and tip angle at the camera's frames) and the calibrated map, by least squares
on the predicted tip angle. The record is simulated with the knob linear between frames
(``simulate``, exact first-order-hold steps): the slave steps the response at its loop rate,
and holding the knob over the frames' 33 ms instead would delay the model by half a frame,
which the fit would then take out of the lags (the slave's free angle then led the tip by
~20 ms on a beating wall). ``delay(f)`` is its
phase delay at f (s) and ``gain(f)`` its amplitude ratio: τ_d(f) and the amplitude loss for
the delay-compensated commands of eqs 6.1 and 6.2. The response is pure and stepped
explicitly: ``step(state, d, dt)`` for the knob, ``tip_step`` for the tip angle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np
from scipy import optimize


@dataclass(frozen=True)
class HandleResponse:
    """Unit-gain lag + creep response of the effective handle (seconds, share)."""

    lag_s: float = 0.0
    creep_frac: float = 0.0
    creep_s: float = 1.0
    dead_time_s: float = 0.0
    fit_rmse: float | None = None
    """Tip-angle RMSE of the fit, rad."""
    tip_lag_s: float = 0.0
    """T_tip: first-order lag of the tip angle behind the map's output, s."""

    def __post_init__(self) -> None:
        for name in ("lag_s", "creep_s", "dead_time_s", "tip_lag_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a finite number ≥ 0, got {v!r}")
        if not 0.0 <= self.creep_frac < 1.0:
            raise ValueError(f"creep_frac: expected 0 ≤ β < 1, got {self.creep_frac!r}")

    # -- time domain ---------------------------------------------------------------------
    def initial(self, d: float) -> tuple[float, float, float]:
        """Steady state (y, z, d) for a handle resting at d (m): the two lags' outputs and the
        last handle sample."""
        return (d, d, d)

    def step(self, state: tuple[float, float, float], d: float, dt: float
             ) -> tuple[tuple[float, float, float], float]:
        """Advance the state by dt (s) to the handle sample d (m), the handle taken as linear
        from the last sample (as ``simulate``: a stage polled at tens of hertz is then not
        taken to jump at its sample times); returns (new state, d_eff)."""
        y, z, d_prev = state
        y_new = _linear_step(y, d_prev, d, dt, self.lag_s)
        z = _linear_step(z, y, y_new, dt, self.creep_s)
        return (y_new, z, d), (1.0 - self.creep_frac) * y_new + self.creep_frac * z

    def tip_step(self, phi: float, u_prev: float, u: float, dt: float) -> float:
        """Tip angle (rad) ``dt`` (s) after it was ``phi`` while the map's output went linearly
        from ``u_prev`` to ``u`` (rad): φ' = (u − φ)/T_tip stepped exactly (``_linear_step``),
        so that stepping at the camera's frame rate loses nothing."""
        return _linear_step(phi, u_prev, u, dt, self.tip_lag_s)

    def tip_angles(self, t: np.ndarray, phi_map: np.ndarray) -> np.ndarray:
        """Tip angles (rad) at times t (s) following the map's outputs ``phi_map`` (rad), from rest."""
        out = np.array(phi_map, dtype=float, copy=True)
        for i in range(1, len(out)):
            out[i] = self.tip_step(out[i - 1], float(phi_map[i - 1]), float(phi_map[i]), float(t[i] - t[i - 1]))
        return out

    def simulate(self, t: np.ndarray, d: np.ndarray) -> np.ndarray:
        """d_eff (m) at times t (s) for handle samples d (m), starting at rest, the handle taken
        as linear between its samples (exact for the lag; the creep, much slower, takes the
        lag's output as linear over a step too)."""
        t = np.asarray(t, float)
        d = np.asarray(d, float)
        if self.dead_time_s > 0:
            d = np.interp(t - self.dead_time_s, t, d)
        out = np.empty_like(d)
        state = self.initial(float(d[0]))
        out[0] = d[0]
        for i in range(1, len(t)):
            state, out[i] = self.step(state, float(d[i]), float(t[i] - t[i - 1]))
        return out

    # -- frequency domain ----------------------------------------------------------------
    def transfer(self, freq_hz: float) -> complex:
        """Complex gain d_eff/d at ``freq_hz``."""
        s = 2j * math.pi * freq_hz
        g1 = 1.0 / (1.0 + s * self.lag_s)
        g2 = g1 / (1.0 + s * self.creep_s)
        tip = 1.0 / (1.0 + s * self.tip_lag_s)
        return ((1.0 - self.creep_frac) * g1 + self.creep_frac * g2) * tip * complex(np.exp(-s * self.dead_time_s))

    def delay(self, freq_hz: float) -> float:
        """Phase delay τ_d(f) = −∠G / (2πf), s (the low-frequency group delay at f → 0)."""
        if not math.isfinite(freq_hz) or freq_hz <= 1e-6:
            return (self.dead_time_s + self.tip_lag_s + (1 - self.creep_frac) * self.lag_s
                    + self.creep_frac * (self.lag_s + self.creep_s))
        phase = -math.atan2(self.transfer(freq_hz).imag, self.transfer(freq_hz).real)
        if phase < 0:
            phase += 2 * math.pi
        return phase / (2 * math.pi * freq_hz)

    def gain(self, freq_hz: float) -> float:
        """|G(f)| (dimensionless)."""
        return abs(self.transfer(freq_hz)) if math.isfinite(freq_hz) else 1.0

    def to_dict(self) -> dict[str, Any]:
        return {"lag_s": self.lag_s, "creep_frac": self.creep_frac, "creep_s": self.creep_s,
                "dead_time_s": self.dead_time_s, "fit_rmse": self.fit_rmse, "tip_lag_s": self.tip_lag_s}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "HandleResponse":
        return cls(**{k: d[k] for k in ("lag_s", "creep_frac", "creep_s", "dead_time_s", "fit_rmse", "tip_lag_s")
                      if k in d})

    # -- identification ------------------------------------------------------------------
    @classmethod
    def fit(cls, t: np.ndarray, handle: np.ndarray, angle: np.ndarray,
            free_angle: Callable[[np.ndarray], np.ndarray]) -> "HandleResponse":
        """Least-squares (lag, creep share, creep time, dead time, tip lag) from a free-space record.

        ``free_angle(d_eff)`` maps an effective-handle trajectory (m) to free-space angles
        (rad), e.g. the calibrated hysteresis map run along it as a play operator; ``angle`` is
        the measured tip angle (rad) at times ``t`` (s) for the handle samples ``handle`` (m),
        taken as linear between them (``simulate``)."""
        t = np.asarray(t, float)
        d = np.asarray(handle, float)
        phi = np.asarray(angle, float)
        if not (t.shape == d.shape == phi.shape) or t.size < 20:
            raise ValueError("fit: t, handle and angle must be equal-length with ≥ 20 samples")
        if np.any(np.diff(t) <= 0):
            raise ValueError("fit: t must be strictly increasing")
        def model(p: np.ndarray) -> "HandleResponse":
            return cls(lag_s=float(p[0]), creep_frac=float(p[1]), creep_s=float(p[2]), dead_time_s=float(p[3]),
                       tip_lag_s=float(p[4]))

        def residual(p: np.ndarray) -> np.ndarray:
            r = model(p)
            return r.tip_angles(t, free_angle(r.simulate(t, d))) - phi

        best = None
        for x0 in ((0.1, 0.1, 1.0, 0.0, 0.02), (0.3, 0.3, 3.0, 0.02, 0.05)):
            sol = optimize.least_squares(residual, x0, bounds=([0.0, 0.0, 0.05, 0.0, 0.0], [3.0, 0.9, 30.0, 0.5, 0.5]),
                                         x_scale=[0.1, 0.1, 1.0, 0.05, 0.05])
            if best is None or sol.cost < best.cost:
                best = sol
        rmse = float(np.sqrt(np.mean(best.fun ** 2)))
        return replace(model(best.x), fit_rmse=rmse)


def _linear_step(x: float, u0: float, u1: float, dt: float, T: float) -> float:
    """x' = (u − x)/T over ``dt`` (s) with u going linearly from ``u0`` to ``u1``: the exact
    (first-order-hold) step; T = 0 follows u at once."""
    if T <= 0:
        return u1
    if dt <= 0:
        return x
    a = math.exp(-dt / T)
    return a * x + (1.0 - a) * u0 + (u1 - u0) * (1.0 - T * (1.0 - a) / dt)
