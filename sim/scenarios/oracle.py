"""The actuator's own limit: the best force a handle trajectory can hold on the moving wall when
the tissue motion is known in advance (an offline optimisation over the trajectory).

The handle trajectory is periodic in the tissue's own phases — the heartbeat's φ_h(t) and,
with respiration, the breath's φ_r(t) (cycles, read from the motion itself: known in
advance) —

    d(t) = d0 + Σ_{k=1..K} (a_k cos 2πkφ_h + b_k sin 2πkφ_h) + Σ_{j=1..J} (c_j cos 2πjφ_r + d_j sin 2πjφ_r)

and reaches the bench as the slave's would: through the slave's safety envelope
(``slave.safety.limit_handle``: 0-21 mm, 20 mm/s, at the slave's 500 Hz) into the stage,
which adds its acceleration limit, then the whole simulated actuation chain (play, creep,
wire drag) and the rod against the moving wall. The cost is the true force's RMS error from
the setpoint over an evaluation window. Levenberg-Marquardt minimises it — a forward-difference
Jacobian once, then kept current by Broyden's rank-one updates, so each further step costs one
bench run — from the best of several starts (the handle trajectories the PID-only and the
compensated slave actually commanded, projected onto the basis, and the best of them with its
periodic part scaled up and down), within a budget of bench
runs; the result is then refined with more harmonics
(``refine_harmonics``): how much that refinement still gains says how close the K-harmonic
optimum is to the bound.

The optimisation window is short (``opt_window_s``, one breath); the bound reported is the
optimised trajectory's RMS error over the scenario's own evaluation window, so it compares
like with like with the slave's figures.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.units import GF, MM
from sim.config import BenchConfig
from sim.world import World
from slave import safety
from slave.config import Limits

SLAVE_RATE_HZ = 500.0
SAMPLE_S = 0.01
"""Force sampling of the cost, s."""
FD_STEP = 0.15 * MM
"""Finite-difference step on every trajectory coefficient, m."""


class _Shifted:
    """A motion read ``t0`` later: a world starting at 0 sees the tissue from ``t0`` on."""

    def __init__(self, motion: Any, t0: float) -> None:
        self.motion, self.t0 = motion, t0

    def position(self, t: Any) -> Any:
        return self.motion.position(np.asarray(t, float) + self.t0)


def motion_phases(motion: Any) -> list[Any]:
    """Phase functions (t → cycles) of the motion's periodic parts: heartbeat first, then the
    breath when there is one."""
    if hasattr(motion, "heart") and hasattr(motion, "breath"):
        return [motion.heart.rate.cycles, motion.breath.rate.cycles]
    if hasattr(motion, "rate"):
        return [motion.rate.cycles]
    raise ValueError("oracle: the motion has no rate profile to build a periodic trajectory on")


@dataclass(frozen=True)
class Basis:
    """The trajectory basis: K heartbeat harmonics, J breath harmonics (0 without a breath)."""

    K: int
    J: int

    @property
    def size(self) -> int:
        return 1 + 2 * (self.K + self.J)

    def matrix(self, t: np.ndarray, phases: list[Any]) -> np.ndarray:
        """Columns [1, cos/sin of each harmonic] at times t (s)."""
        cols = [np.ones_like(t)]
        for fn, n in zip(phases, (self.K, self.J)):
            ph = 2.0 * math.pi * np.asarray(fn(t), float)
            for k in range(1, n + 1):
                cols += [np.cos(k * ph), np.sin(k * ph)]
        return np.stack(cols, axis=1)

    def positions_in(self, other: "Basis") -> list[int]:
        """Where each of this basis' coefficients sits in the larger basis ``other``."""
        head = 1 + 2 * self.K
        return list(range(head)) + [1 + 2 * other.K + i for i in range(2 * self.J)]

    def widen(self, p: np.ndarray, K: int, J: int) -> np.ndarray:
        """Coefficients ``p`` of this basis in a larger one (the new harmonics zero)."""
        out = np.zeros(1 + 2 * (K + J))
        out[0] = p[0]
        out[1:1 + 2 * self.K] = p[1:1 + 2 * self.K]
        out[1 + 2 * K:1 + 2 * K + 2 * self.J] = p[1 + 2 * self.K:]
        return out


def simulate(cfg: BenchConfig, motion: Any, handle: np.ndarray, t0: float, t_eval: float, t1: float,
             seed: int = 0, limits: Limits | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive the bench with the handle trajectory ``handle`` (m, one value per slave tick from
    t0, s) through the safety envelope; returns (t, true force N, commanded handle m) sampled
    every ``SAMPLE_S`` over [t_eval, t1]."""
    lim = limits or Limits()
    dt = 1.0 / SLAVE_RATE_HZ
    d0 = float(np.clip(handle[0], lim.handle_min, lim.handle_max))
    world = World(cfg, seed=seed, motion=_Shifted(motion, t0), handle0=d0)
    every = int(round(SAMPLE_S / dt))
    prev = d0
    ts, fs, hs = [], [], []
    n = int(round((t1 - t0) / dt))
    k_eval = int(round((t_eval - t0) / dt))
    for k in range(1, n + 1):
        cmd = safety.limit_handle(float(handle[min(k, len(handle) - 1)]), prev, dt, lim)
        prev = cmd.position
        world.actuator.command(cmd.position, cmd.speed)
        world.advance(k * dt)
        if k >= k_eval and (k - k_eval) % every == 0:
            ts.append(t0 + k * dt)
            fs.append(world.truth().force_magnitude)
            hs.append(cmd.position)
    return np.asarray(ts), np.asarray(fs), np.asarray(hs)


@dataclass
class OracleResult:
    rms_gf: float
    """Force RMS error over the evaluation window, gf."""
    opt_rms_gf: float
    """Over the optimisation window, gf."""
    refined_rms_gf: float | None
    """Over the optimisation window with the refined (more harmonics) trajectory, gf."""
    params: list[float]
    basis: tuple[int, int]
    evaluations: int
    starts: dict[str, float]
    """Optimisation-window RMS (gf) reached from each start."""
    in_band_frac: float
    max_force_gf: float
    speed_limited_frac: float
    """Share of the evaluation window the commanded handle moved at the speed limit."""
    range_limited_frac: float
    """Share of the evaluation window the commanded handle sat at a travel end."""


def optimise(cfg: BenchConfig, motion: Any, setpoint_n: float, t_eval: float, t_end: float,
             starts: dict[str, tuple[np.ndarray, np.ndarray]], K: int = 4, J: int = 1,
             refine_harmonics: int = 2, warmup_s: float = 2.0, opt_window_s: float = 5.0,
             max_runs: int = 40, seed: int = 0, verbose: bool = False,
             start_gains: tuple[float, ...] = (0.6, 1.4)) -> OracleResult:
    """Best periodic handle trajectory (see the module docstring). ``starts``: name → (t, handle m)
    records to project onto the basis as starting points, the best of them also tried with its
    periodic part scaled by each of ``start_gains``; ``max_runs``: bench runs for the
    K-harmonic search (the refinement takes about half as many again)."""
    from shared.metrics import in_band_frac
    phases = motion_phases(motion)
    J = J if len(phases) > 1 else 0
    basis = Basis(K, J)
    dt = 1.0 / SLAVE_RATE_HZ
    t0 = max(0.0, t_eval - warmup_s)
    t_opt = min(t_end, t_eval + opt_window_s)
    evals = [0]

    def traj(b: Basis, p: np.ndarray, t1: float) -> np.ndarray:
        t = t0 + dt * np.arange(int(round((t1 - t0) / dt)) + 1)
        return b.matrix(t, phases) @ p

    def residual(b: Basis, p: np.ndarray) -> np.ndarray:
        evals[0] += 1
        _, f, _ = simulate(cfg, motion, traj(b, p, t_opt), t0, t_eval, t_opt, seed)
        return (f - setpoint_n) / GF

    def rms(r: np.ndarray) -> float:
        return float(np.sqrt(np.mean(r ** 2)))

    def bounded(b: Basis, p: np.ndarray) -> np.ndarray:
        lo = np.r_[0.0, np.full(b.size - 1, -10.0 * MM)]
        hi = np.r_[21.0 * MM, np.full(b.size - 1, 10.0 * MM)]
        return np.clip(p, lo, hi)

    def jacobian(b: Basis, p: np.ndarray, r0: np.ndarray, columns: range, Jac: np.ndarray | None) -> np.ndarray:
        # forward differences with an absolute step: the speed clamp makes the cost kinked, and
        # relative steps on coefficients near zero would fall below the bench's resolution
        out = np.zeros((r0.size, b.size)) if Jac is None else Jac
        for i in columns:
            q = np.array(p, float)
            q[i] += FD_STEP
            out[:, i] = (residual(b, q) - r0) / FD_STEP
        return out

    def search(b: Basis, p: np.ndarray, r: np.ndarray, Jac: np.ndarray, runs: int, tag: str
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Levenberg-Marquardt steps on a Jacobian kept current by Broyden's rank-one update:
        one bench run per step; a step that does not lower the cost raises the damping."""
        lam = 1e-2
        stop = evals[0] + runs
        while evals[0] < stop:
            JtJ = Jac.T @ Jac
            step = -np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ) + 1e-12), Jac.T @ r)
            q = bounded(b, p + step)
            r_new = residual(b, q)
            dp = q - p
            if dp @ dp > 0:  # Broyden: J ← J + (Δr − JΔp)Δpᵀ/ΔpᵀΔp
                Jac = Jac + np.outer(r_new - r - Jac @ dp, dp) / (dp @ dp)
            if rms(r_new) < rms(r):
                p, r, lam = q, r_new, max(lam / 3.0, 1e-4)
            else:
                lam *= 4.0
            if verbose:
                print(f"  oracle {tag}: {rms(r):.2f} gf RMS ({evals[0]} runs)", file=sys.stderr, flush=True)
        return p, r, Jac

    if not starts:
        raise ValueError("oracle: needs at least one starting trajectory")
    reached: dict[str, float] = {}
    tried: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, (t, h) in starts.items():  # each recorded trajectory, projected onto the basis
        m = (np.asarray(t) >= t_eval) & (np.asarray(t) <= t_end)
        p0 = bounded(basis, np.linalg.lstsq(basis.matrix(np.asarray(t)[m], phases), np.asarray(h)[m], rcond=None)[0])
        r0 = residual(basis, p0)
        tried[name] = (p0, r0)
        reached[name] = rms(r0)
    best = min(tried, key=lambda n: reached[n])
    # a recorded trajectory may be right in shape and wrong in size (the slave's feed-forward
    # scaled down, or clamped by the speed limit): its periodic part scaled up and down too
    for gain in start_gains:
        p0 = np.array(tried[best][0], float)
        p0[1:] *= gain
        p0 = bounded(basis, p0)
        name = f"{best}×{gain:g}"
        r0 = residual(basis, p0)
        tried[name] = (p0, r0)
        reached[name] = rms(r0)
    best = min(tried, key=lambda n: reached[n])
    p, r = tried[best]
    Jac = jacobian(basis, p, r, range(basis.size), None)
    p, r, Jac = search(basis, p, r, Jac, max(1, max_runs - evals[0]), f"K={K} from {best}")
    best_p, best_r = p, rms(r)
    refined_r = None
    final_basis, final_p = basis, best_p
    if refine_harmonics > 0:
        fine = Basis(K + refine_harmonics, J)
        pf = fine.size
        p_f = basis.widen(p, fine.K, fine.J)
        J_f = np.zeros((r.size, pf))
        mapped = basis.positions_in(fine)
        J_f[:, mapped] = Jac  # the known columns; difference only the new harmonics
        J_f = jacobian(fine, p_f, r, [j for j in range(pf) if j not in set(mapped)], J_f)
        p_f, r_f, _ = search(fine, p_f, r, J_f, max(2, max_runs // 3), f"refined K={fine.K}")
        refined_r = rms(r_f)
        if refined_r < best_r:
            final_basis, final_p = fine, p_f
    t, f, h = simulate(cfg, motion, traj(final_basis, final_p, t_end), t0, t_eval, t_end, seed)
    lim = Limits()
    v = np.abs(np.diff(h)) / SAMPLE_S
    return OracleResult(
        rms_gf=rms((f - setpoint_n) / GF), opt_rms_gf=best_r, refined_rms_gf=refined_r,
        params=[float(x) for x in final_p], basis=(final_basis.K, final_basis.J), evaluations=evals[0],
        starts=reached, in_band_frac=in_band_frac(f), max_force_gf=float(np.max(f)) / GF,
        speed_limited_frac=float(np.mean(v >= 0.98 * lim.speed_max)) if v.size else 0.0,
        range_limited_frac=float(np.mean((h <= lim.handle_min + 1e-6) | (h >= lim.handle_max - 1e-6))))
