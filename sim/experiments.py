"""Free-space bench experiments of thesis §6.3, as pure functions of a bench configuration.

* :func:`static_sweep` (§6.3.1): the knob is stepped slowly 0 → 21 mm → 0 and the tip is
  allowed to settle at each step; returns the tip angle per step and the direction
  (``push``: knob displacement increasing, ``pull``: decreasing).
* :func:`frequency_response` (§6.3.2, Table 6.1): the knob follows a sinusoid of
  ``amplitude`` about ``centre`` for each frequency, starting at its lowest point. The default
  is the full travel, 0 → 21 mm → 0: the thesis defines its features over that range (PL
  "from d = 0 to d = 22 mm and back", Φmin "when d = 0", Φmax "for d = 22 mm"), although its
  text also mentions a 6 mm command about 14 mm; ``centre``/``amplitude`` select either. At
  full travel the stage's 20 mm/s limit is reached above ~0.3 Hz, so the knob itself falls
  behind the command and short of the ends there. After one warm-up cycle (≥ 5 s) the
  features are averaged over the whole cycles of a ``window_s`` (20 s) window:

  - ``tip_freq_hz`` F_t: 1 / mean interval between upward crossings of the tip angle's mean,
  - ``loop_width_mm`` LW: widest gap between the two branches (tip angle rising / falling)
    of the tip position loop, as the larger of the two directed Hausdorff distances,
  - ``path_length_mm`` PL: length of the tip path per cycle,
  - ``phi_min_deg`` / ``phi_max_deg``: extreme tip angles per cycle,
  - ``delay_s`` τ_d: from the commanded knob displacement crossing d = 14 mm upward (the
    thesis' definition; :data:`DELAY_REFERENCE`, clipped into the sinusoid's range) to the tip
    angle crossing its mean (time average over the window) upward. The command is the reference, as the thesis' bench
    commanded the stage, so the stage's own lag at its speed limit is part of the delay.

  The tip position is the distal red marker's (the thesis tracks the marker closest to the
  ablation tip). In free space the rod's equilibrium is its rest shape (no load), so the shape
  comes in closed form from :meth:`sim.rod.Rod.free_angles`; all frequencies run as one
  batch through the same stage and wire-chain code as :class:`sim.world.World`.
"""
from __future__ import annotations

import sys
from collections.abc import Sequence

import numpy as np

from sim.actuation import stage_step
from sim.config import BenchConfig
from sim.world import build_chain, build_rod

CENTRE = 0.0105
AMPLITUDE = 0.0105
DELAY_REFERENCE = 0.014
"""Knob displacement from whose crossing τ_d is timed, m (thesis: "when d = 14 mm")."""
WINDOW_S = 20.0


def static_sweep(cfg: BenchConfig, step_mm: float = 1.0, speed: float = 0.002, settle_s: float | None = None,
                 dt: float = 0.01) -> dict[str, list]:
    """Tip angle vs knob displacement, stepping 0 → stage_max → 0 (see the module docstring).
    ``settle_s`` defaults to five of the chain's slowest time constants."""
    if not step_mm > 0:
        raise ValueError(f"step_mm must be positive, got {step_mm!r}")
    a = cfg.actuation
    rod = build_rod(cfg)
    chain = build_chain(cfg, rod, d0=a.stage_min)
    settle = 5.0 * max(a.creep_s, a.lag_s) if settle_s is None else float(settle_s)
    top_mm = a.stage_max * 1e3
    up = np.arange(a.stage_min * 1e3, top_mm + 1e-9, step_mm)
    if up[-1] < top_mm - 1e-9:
        up = np.append(up, top_mm)
    targets = np.concatenate([up, up[-2::-1]])
    directions = ["push"] * len(up) + ["pull"] * (len(up) - 1)
    pos, vel = np.float64(a.stage_min), np.float64(0.0)
    angles = []
    for d_mm in targets:
        target = np.float64(d_mm * 1e-3)
        t = 0.0
        while t < settle or abs(pos - target) > 1e-12:
            pos, vel = stage_step(pos, vel, target, np.float64(speed), a.max_accel, dt)
            chain.step(pos, dt)
            t += dt
        angles.append(float(np.degrees(chain.free_tip_angle())))
    return {"handle_mm": [round(float(v), 6) for v in targets], "tip_angle_deg": angles, "direction": directions}


def simulate_sinusoid(cfg: BenchConfig, freqs_hz: Sequence[float], centre: float = CENTRE,
                      amplitude: float = AMPLITUDE, window_s: float = WINDOW_S, dt: float = 0.001,
                      progress: bool = False) -> list[dict[str, np.ndarray | float]]:
    """Run the sinusoidal knob command for each frequency (one batch); per frequency, the
    record from the start of the warm-up cycle: ``t`` (s, 0 = warm-up end), ``d`` (stage, m),
    ``command`` (m), ``phi``
    (rad), ``xy`` (distal marker, m), plus ``freq``, ``cycles``."""
    f = np.asarray([float(v) for v in freqs_hz])
    if f.size == 0 or np.any(~np.isfinite(f)) or np.any(f <= 0) or np.any(f > 5.0):
        raise ValueError("freq must be positive frequencies up to 5 Hz")
    a = cfg.actuation
    if not (a.stage_min <= centre - amplitude and centre + amplitude <= a.stage_max and amplitude > 0):
        raise ValueError("the sinusoid must stay within the stage travel")
    rod = build_rod(cfg)
    n = f.size
    chain = build_chain(cfg, rod, shape=(n,), d0=centre - amplitude)
    warm = np.maximum(1.0 / f, 5.0)
    cycles = np.maximum(1, np.floor(window_s * f + 1e-9)).astype(int)
    total = warm + cycles / f
    steps = int(np.ceil(total.max() / dt)) + 1
    pos = np.full(n, centre - amplitude)
    vel = np.zeros(n)
    vmax = np.full(n, a.max_speed)
    offsets = np.array(cfg.catheter.marker_offsets[1])
    rec_d = np.empty((steps, n))
    rec_cmd = np.empty((steps, n))
    rec_phi = np.empty((steps, n))
    rec_xy = np.empty((steps, n, 2))
    omega = 2 * np.pi * f
    for k in range(steps):
        t = k * dt
        if k:
            target = centre - amplitude * np.cos(omega * t)
            pos, vel = stage_step(pos, vel, target, vmax, a.max_accel, dt)
            chain.step(pos, dt)
        q = rod.free_angles(chain.alpha(), chain.slip0)
        rec_d[k] = pos
        rec_cmd[k] = centre - amplitude * np.cos(omega * t)
        rec_phi[k] = q[:, -1]
        rec_xy[k] = rod.point_on_tip(q, offsets)[:, 0, :]
        if progress and k % 5000 == 0:
            print(f"  simulated {t:.1f}/{total.max():.1f} s", file=sys.stderr, flush=True)
    out = []
    times = np.arange(steps) * dt
    for i in range(n):
        keep = times <= total[i] + 1e-9
        out.append({"t": times[keep] - warm[i], "d": rec_d[keep, i], "command": rec_cmd[keep, i], "phi": rec_phi[keep, i],
                    "xy": rec_xy[keep, i], "freq": float(f[i]), "cycles": int(cycles[i]), "centre": centre,
                    "amplitude": amplitude})
    return out


def _crossings_up(t: np.ndarray, x: np.ndarray, level: float) -> np.ndarray:
    """Times (interpolated) where x crosses ``level`` upward."""
    a, b = x[:-1] - level, x[1:] - level
    idx = np.flatnonzero((a < 0) & (b >= 0))
    frac = a[idx] / (a[idx] - b[idx])
    return t[idx] + frac * (t[idx + 1] - t[idx])


def _seg_dist(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point (P×2) to the polyline ``poly`` (M×2)."""
    if len(poly) < 2:
        return np.linalg.norm(points - poly[:1], axis=1)
    a, b = poly[:-1], poly[1:]
    ab = b - a
    l2 = np.maximum(np.sum(ab * ab, axis=1), 1e-30)
    ap = points[:, None, :] - a[None, :, :]
    u = np.clip(np.sum(ap * ab[None], axis=2) / l2[None], 0.0, 1.0)
    closest = a[None] + u[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None, :] - closest, axis=2), axis=1)


def _loop_width(xy: np.ndarray, phi: np.ndarray, max_points: int = 300) -> float:
    dphi = np.diff(phi)
    scale = max(np.max(np.abs(dphi)), 1e-15)
    rising = np.flatnonzero(dphi > 1e-6 * scale)
    falling = np.flatnonzero(dphi < -1e-6 * scale)
    if len(rising) < 2 or len(falling) < 2:
        return 0.0
    r = xy[rising][:: max(1, len(rising) // max_points)]
    fl = xy[falling][:: max(1, len(falling) // max_points)]
    return float(max(np.max(_seg_dist(r, fl)), np.max(_seg_dist(fl, r))))


def features(rec: dict) -> dict[str, float]:
    """Table 6.1 features of one :func:`simulate_sinusoid` record (see the module docstring)."""
    t, d, phi, xy, f, n = rec["t"], rec["d"], rec["phi"], rec["xy"], rec["freq"], rec["cycles"]
    period = 1.0 / f
    win = t >= -1e-9
    phi_mean = float(np.mean(phi[win][:-1]))
    ups = _crossings_up(t, phi, phi_mean)
    ups_all = ups[ups >= -period]
    tip_freq = 1.0 / float(np.mean(np.diff(ups_all))) if len(ups_all) >= 2 else float("nan")
    mins, maxs, paths, widths, delays = [], [], [], [], []
    lo_d, hi_d = rec["centre"] - rec["amplitude"], rec["centre"] + rec["amplitude"]
    ref = min(max(DELAY_REFERENCE, lo_d + 0.05 * (hi_d - lo_d)), hi_d - 0.05 * (hi_d - lo_d))
    d_ups = _crossings_up(t, rec["command"], ref)
    for k in range(n):
        lo, hi = k * period, (k + 1) * period
        sel = (t >= lo - 1e-9) & (t <= hi + 1e-9)
        p = phi[sel]
        mins.append(np.min(p))
        maxs.append(np.max(p))
        seg = xy[sel]
        paths.append(np.sum(np.linalg.norm(np.diff(seg, axis=0), axis=1)))
        widths.append(_loop_width(seg, p))
        dk = d_ups[(d_ups >= lo) & (d_ups < hi)]
        if len(dk):
            after = ups[ups > dk[0]]
            if len(after):
                delays.append(after[0] - dk[0])
    return {
        "freq_hz": f,
        "tip_freq_hz": tip_freq,
        "loop_width_mm": float(np.mean(widths)) * 1e3,
        "path_length_mm": float(np.mean(paths)) * 1e3,
        "phi_min_deg": float(np.degrees(np.mean(mins))),
        "phi_max_deg": float(np.degrees(np.mean(maxs))),
        "delay_s": float(np.mean(delays)) if delays else float("nan"),
    }


def frequency_response(cfg: BenchConfig, freqs_hz: Sequence[float], centre: float = CENTRE,
                       amplitude: float = AMPLITUDE, window_s: float = WINDOW_S, dt: float = 0.001,
                       progress: bool = False) -> list[dict[str, float]]:
    """One row of Table 6.1's features per frequency (see the module docstring)."""
    recs = simulate_sinusoid(cfg, freqs_hz, centre, amplitude, window_s, dt, progress)
    return [features(r) for r in recs]


__all__ = ["static_sweep", "frequency_response", "simulate_sinusoid", "features", "CENTRE", "AMPLITUDE"]
