"""Identify the pull-wire chain's parameters against thesis Table 6.1 (scipy least squares).

The free parameters of :class:`sim.config.ActuationConfig` — curvature map gain, exponent and
slack (eq 3.12's power form), play half-widths at the base and at the distal end, wire lag,
creep fraction and time constant, bending lag, shaft shortening and its sheath play, the
wire's capstan friction and its reversal travel, the wire's viscous drag — are fitted so that
the simulated sinusoidal sweep (:func:`sim.experiments.frequency_response`, full travel
0-21 mm) reproduces, for each row 0.05-0.63 Hz, the delay τ_d, the angle range Φmax − Φmin
and the loop width LW, while the static free-space map keeps the shape of §6.3.1 (little
bending below ~8 mm, beyond 90° at 21 mm). Each residual is divided by its tolerance (35 %
delay, 25 % range, 25 % loop width), so a fit with all |r| < 1 meets those tolerances.

Run ``python -m sim.identify [--write]``; ``--write`` stores the result in
``sim/bench_default.json`` (the other sections are kept). Progress goes to stderr, the
fitted parameters and the table side by side to stdout as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from shared.reference import PATH as THESIS_TABLES_PATH
from shared.reference import thesis_value
from sim.actuation import free_angle_deg, joint_weights
from sim.config import DEFAULT_PATH, ActuationConfig, BenchConfig, load_bench_config
from sim.experiments import frequency_response
from sim.world import build_rod

REFERENCE = THESIS_TABLES_PATH
"""The project's data file of the thesis' tables (``shared/reference/thesis_tables.json``)."""
TABLE6_1 = tuple(tuple(float(v) for v in row) for row in thesis_value("table6_1_frequency_response.rows"))
"""Thesis Table 6.1 rows: Fa_hz, Ft_hz, LW_mm, PL_mm, phi_min_deg, phi_max_deg, tau_d_s."""
TABLE_KEYS = ("freq_hz", "tip_freq_hz", "loop_width_mm", "path_length_mm", "phi_min_deg", "phi_max_deg", "delay_s")
FIT_FREQS = (0.05, 0.13, 0.25, 0.36, 0.46, 0.52, 0.63)
TOL_DELAY, TOL_RANGE, TOL_LW = 0.35, 0.25, 0.25
STATIC_MIN_DEG_AT_MAX = 95.0
"""Free-space angle the fit must reach at full travel (issue: beyond 90° at 21 mm, with margin)."""
STATIC_MAX_DEG_AT_8MM = 12.0
"""Largest free-space angle allowed at 8 mm ("little bending below ~8 mm")."""
NAMES = ("map_gain_deg", "map_exponent", "slack_mm", "play_base_mm", "play_tip_mm", "lag_s", "creep_frac", "creep_s",
         "tip_lag_s", "shortening", "sheath_play_mm", "wire_friction", "friction_transition_mm", "wire_drag_s")
LOG = (True, False, False, False, False, True, False, True, True, False, False, False, True, False)
LOWER = (1e-5, 1.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.2, 0.01, 0.0, 0.0, 0.0, 0.05, 0.0)
UPPER = (5.0, 5.0, 10.0, 4.0, 1.2, 2.0, 0.9, 20.0, 2.0, 0.6, 4.0, 0.3, 5.0, 10.0)
# play_tip_mm and wire_friction are capped so that the free-space curvature stays close to
# ch. 5's plateau (constant from 2 to 6 cm): both skew the curvature along the section.


def table6_1(path: Path | None = None) -> list[dict[str, float]]:
    """Rows of Table 6.1 as dicts with the ``frequency-response`` keys: from ``path`` (a
    file in the thesis-tables format) when given, else the project's (:data:`TABLE6_1`)."""
    rows = TABLE6_1 if path is None else json.loads(Path(path).read_text())["table6_1_frequency_response"]["rows"]
    return [dict(zip(TABLE_KEYS, map(float, row))) for row in rows]


def _to_params(x: np.ndarray, names: tuple[str, ...] = NAMES) -> dict[str, float]:
    return {n: float(np.exp(v) if LOG[NAMES.index(n)] else v) for n, v in zip(names, x)}


def _to_x(act: ActuationConfig, names: tuple[str, ...] = NAMES) -> np.ndarray:
    return np.array([np.log(getattr(act, n)) if LOG[NAMES.index(n)] else getattr(act, n) for n in names])


def static_angles(cfg: BenchConfig, handle: np.ndarray) -> np.ndarray:
    """Settled free-space tip angle (deg) after pushing slowly to each ``handle`` (m)."""
    rod = build_rod(cfg)
    w = joint_weights(rod.s_joint, rod.cell, cfg.catheter)
    frac = rod.s_joint / cfg.catheter.flex_length
    a = cfg.actuation
    b = 1e-3 * (a.play_base_mm + (a.play_tip_mm - a.play_base_mm) * frac)
    u = np.maximum(np.asarray(handle, dtype=float)[..., None] - b, 0.0)
    return np.sum(free_angle_deg(u, a) * w, axis=-1)


def residuals(x: np.ndarray, base: BenchConfig, ref: list[dict[str, float]], dt: float,
              names: tuple[str, ...] = NAMES) -> np.ndarray:
    cfg = replace(base, actuation=replace(base.actuation, **_to_params(x, names)))
    rows = frequency_response(cfg, [r["freq_hz"] for r in ref], dt=dt)
    r = []
    for sim, tab in zip(rows, ref):
        r.append((sim["delay_s"] / tab["delay_s"] - 1.0) / TOL_DELAY)
        rng_sim = sim["phi_max_deg"] - sim["phi_min_deg"]
        rng_tab = tab["phi_max_deg"] - tab["phi_min_deg"]
        r.append((rng_sim / rng_tab - 1.0) / TOL_RANGE)
    for sim, tab in zip(rows, ref):
        r.append((sim["loop_width_mm"] / tab["loop_width_mm"] - 1.0) / TOL_LW)
    a21, a8 = static_angles(cfg, np.array([cfg.actuation.stage_max, 0.008]))
    r.append(max(0.0, STATIC_MIN_DEG_AT_MAX - a21) / 2.0)
    r.append(max(0.0, a8 - STATIC_MAX_DEG_AT_8MM) / 2.0)
    return np.nan_to_num(np.asarray(r), nan=10.0)


class _Budget(Exception):
    pass


def identify(base: BenchConfig, dt: float = 0.002, max_nfev: int = 200, max_seconds: float | None = None,
             verbose: bool = True, names: tuple[str, ...] = NAMES) -> tuple[ActuationConfig, dict]:
    """Fit the chain's parameters ``names`` (default all of :data:`NAMES`; the others are held
    at ``base``), starting from ``base``; returns the fitted config section and a report.
    ``max_seconds`` bounds the search (the best point so far is kept)."""
    unknown = [n for n in names if n not in NAMES]
    if unknown or not names:
        raise ValueError(f"names must be a non-empty subset of {NAMES}, got {unknown or names}")
    ref = [r for r in table6_1() if r["freq_hz"] in FIT_FREQS]
    x0 = _to_x(base.actuation, names)
    idx = [NAMES.index(n) for n in names]
    lo = np.array([np.log(LOWER[i]) if LOG[i] else LOWER[i] for i in idx])
    hi = np.array([np.log(UPPER[i]) if LOG[i] else UPPER[i] for i in idx])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    calls = [0]
    best: dict = {"cost": np.inf, "x": x0, "r": None}
    t_start = time.monotonic()

    def fun(x: np.ndarray) -> np.ndarray:
        if max_seconds is not None and time.monotonic() - t_start > max_seconds:
            raise _Budget
        calls[0] += 1
        r = residuals(x, base, ref, dt, names)
        cost = 0.5 * float(r @ r)
        if cost < best["cost"]:
            best.update(cost=cost, x=np.array(x), r=r)
        if verbose:
            print(f"[{calls[0]}] cost {0.5 * float(r @ r):.4f} max|r| {float(np.max(np.abs(r))):.3f} "
                  f"{_to_params(x, names)}", file=sys.stderr, flush=True)
        return r

    try:
        sol = least_squares(fun, x0, bounds=(lo, hi), diff_step=1e-2, max_nfev=max_nfev, x_scale="jac")
        status = int(sol.status)
    except _Budget:
        status = -2                                            # time budget reached: best point so far
    act = replace(base.actuation, **_to_params(best["x"], names))
    report = {"cost": float(best["cost"]), "max_abs_residual": float(np.max(np.abs(best["r"]))),
              "evaluations": calls[0], "status": status, "params": _to_params(best["x"], names),
              "residuals_over_tolerance": [float(v) for v in best["r"]]}
    return act, report


def compare(cfg: BenchConfig, dt: float = 0.001) -> list[dict[str, float]]:
    """Table 6.1 and the simulated rows side by side (all rows, 0.02 Hz included)."""
    ref = table6_1()
    rows = frequency_response(cfg, [r["freq_hz"] for r in ref], dt=dt)
    out = []
    for sim, tab in zip(rows, ref):
        rs, rt = sim["phi_max_deg"] - sim["phi_min_deg"], tab["phi_max_deg"] - tab["phi_min_deg"]
        out.append({"freq_hz": tab["freq_hz"], "delay_s_table": tab["delay_s"], "delay_s_sim": sim["delay_s"],
                    "delay_err_pct": 100 * (sim["delay_s"] / tab["delay_s"] - 1),
                    "range_deg_table": rt, "range_deg_sim": rs, "range_err_pct": 100 * (rs / rt - 1),
                    "loop_width_mm_table": tab["loop_width_mm"], "loop_width_mm_sim": sim["loop_width_mm"],
                    "path_length_mm_table": tab["path_length_mm"], "path_length_mm_sim": sim["path_length_mm"],
                    "tip_freq_hz_sim": sim["tip_freq_hz"]})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.identify", description=__doc__.splitlines()[0])
    p.add_argument("--config", help="bench config to start from (default: sim/bench_default.json)")
    p.add_argument("--write", action="store_true", help="store the fit in sim/bench_default.json")
    p.add_argument("--max-nfev", type=int, default=200)
    p.add_argument("--max-seconds", type=float, default=None, help="stop the search after this long, keep the best")
    p.add_argument("--compare-only", action="store_true", help="no fit: print the comparison for the config")
    p.add_argument("--only", nargs="+", choices=NAMES, metavar="NAME",
                   help="fit only these parameters, hold the others at the starting config")
    args = p.parse_args(argv)
    base = load_bench_config(args.config) if (args.config or DEFAULT_PATH.exists()) else BenchConfig()
    if args.compare_only:
        print(json.dumps({"comparison": compare(base)}, indent=1))
        return 0
    act, report = identify(base, max_nfev=args.max_nfev, max_seconds=args.max_seconds,
                           names=tuple(args.only) if args.only else NAMES)
    cfg = replace(base, actuation=act)
    report["comparison"] = compare(cfg)
    print(json.dumps(report, indent=1))
    if args.write:
        data = json.loads(DEFAULT_PATH.read_text()) if DEFAULT_PATH.exists() else {"version": base.version}
        data["actuation"] = {k: v for k, v in cfg.to_dict()["actuation"].items()}
        notes = data.setdefault("_notes", {})
        r = np.abs(report["residuals_over_tolerance"])
        which = f"only {', '.join(args.only)}, the others held from the previous fit" if args.only else "all parameters"
        notes["actuation"] = (f"fitted by sim/identify.py against Table 6.1 (rows {FIT_FREQS[0]}-{FIT_FREQS[-1]} Hz; {which}): "
                              f"cost {report['cost']:.4f}; delay and range rows max |error/tolerance| "
                              f"{float(np.max(r[:2 * len(FIT_FREQS)])):.3f}; loop width rows max |error/tolerance| "
                              f"{float(np.max(r[2 * len(FIT_FREQS):3 * len(FIT_FREQS)])):.3f}")
        DEFAULT_PATH.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {DEFAULT_PATH}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
