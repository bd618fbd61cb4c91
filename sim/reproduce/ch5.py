"""Chapter 5 on the simulated bench: Table 5.2 (free-space kinematic models), Tables 5.3/5.4
(force-range confusion of two catheters) and §5.5.3 (where a shape sensor should sit).

Table 5.2's four models predict the end of the flexing section (x7, y7, Φ) from the knob
position, and are scored against the held-out session's camera frames (the centerline at the
flexing section's end, the body's slip in the sheath allowed for):

* the D-H model of Table 5.1 with every joint variable mapped to the knob position (a
  quadratic per knob direction, fitted on the training session's frames);
* the same with θ1 read from the frame's curvature (eq 5.8), the thesis' third method;
* a constant-curvature arc fitted to the frame's centerline;
* the calibration file's PRB 3R bent about its free configuration (its tip moved back by the
  rigid tip's length).
"""
from __future__ import annotations


from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shared.models import kinematics as kin  # noqa: E402
from shared.reference import thesis_value  # noqa: E402
from sim.reproduce.context import HELD_OUT_SEED, TRAIN_SEED, Context  # noqa: E402
from sim.reproduce.rows import row  # noqa: E402

ERROR_FACTOR = 1.5
"""Error rows pass within this multiple of the thesis' value."""
MIN_HANDLE = 0.010
"""Knob positions (m) from which the bench's tip bends noticeably: the thesis' 7-15 mm of its
catheter's 0-15 mm range is, on this bench's 0-21 mm, its upper half."""
ARC_MM = (20.0, 60.0)
"""Constant-curvature section of the D-H model (ch. 5: 2 to 6 cm from the base), mm."""
MODELS = (("dh-mapping", "proposed_dh_theta1_mapping", "D-H model, every variable mapped from the knob"),
          ("dh-curvature", "proposed_dh_theta1_curvature", "D-H model, θ1 from the frame's curvature"),
          ("constant-curvature", "constant_curvature", "constant-curvature arc"),
          ("prb3r", "prb3r", "PRB 3R of the calibration file"))


def _flex_end(m, flex_mm: float) -> tuple[float, np.ndarray, np.ndarray] | None:
    """(arc length s7 mm, centerline up to it as (s, x, y, κ) mm arrays, reference [x7, y7, Φ] m/rad)."""
    sh = m.shape
    if sh is None:
        return None
    s7 = flex_mm + m.slip * 1e3
    if not (ARC_MM[1] < s7 <= sh.s_mm[-1]):
        return None
    keep = sh.s_mm <= s7
    s = np.append(sh.s_mm[keep], s7)
    x = np.append(sh.x_mm[keep], np.interp(s7, sh.s_mm, sh.x_mm))
    y = np.append(sh.y_mm[keep], np.interp(s7, sh.s_mm, sh.y_mm))
    k = np.append(sh.curvature_per_mm[keep], np.interp(s7, sh.s_mm, sh.curvature_per_mm))
    ref = np.array([x[-1] * 1e-3, y[-1] * 1e-3, float(np.interp(s7, sh.s_mm, sh.angle_rad))])
    return s7, np.stack([s, x, y, k]), ref


def _samples(ctx: Context, seed: int, flex_mm: float) -> list[tuple]:
    free, _ = ctx.measured(seed)
    out = []
    for m in free:
        if m.handle >= MIN_HANDLE:
            fe = _flex_end(m, flex_mm)
            if fe is not None:
                out.append((m, *fe))
    return out


def _dh_of(curve: np.ndarray, theta1: str, slip: float) -> kin.DHTip:
    """D-H joint variables of a frame's centerline up to P7; the constant-curvature section
    is the material one, moved along the frame by the body's slip (m)."""
    s, x, y, k = curve * np.array([[1e-3], [1e-3], [1e-3], [1e3]])
    lo, hi = ARC_MM[0] * 1e-3 + slip, ARC_MM[1] * 1e-3 + slip
    return kin.dh_from_shape(s, x, y, lo, hi, curvature=k, theta1=theta1)


def _mapping(train: list[tuple]) -> dict[str, np.ndarray]:
    """Per knob direction, a quadratic in the knob position for each D-H joint variable."""
    maps = {}
    for direction in ("push", "pull"):
        rows = [(m.handle, _dh_of(curve, "chord", m.slip).as_array()) for m, _, curve, _ in train if m.direction == direction]
        if len(rows) >= 3:
            h = np.array([r[0] for r in rows])
            q = np.array([r[1] for r in rows])
            maps[direction] = np.array([np.polyfit(h, q[:, j], 2) for j in range(7)])
    if not maps:
        raise ValueError("Table 5.2: too few bent free-space frames in the training session")
    return maps


def _mapped_q(maps: dict, handle: float, direction: str) -> np.ndarray:
    coeffs = maps.get(direction, next(iter(maps.values())))
    return np.array([np.polyval(c, handle) for c in coeffs])


def table_5_2(ctx: Context) -> list[dict]:
    from slave.calibrate import online_rest
    cal, _ = ctx.calibration()
    flex_mm = cal.geometry.flex_length * 1e3
    train = _samples(ctx, TRAIN_SEED, flex_mm)
    test = _samples(ctx, HELD_OUT_SEED, flex_mm)
    if not test:
        raise ValueError("Table 5.2: no bent free-space frame in the held-out session")
    maps = _mapping(train)
    refs = np.array([ref for *_, ref in test])
    pred = {name: [] for name, *_ in MODELS}
    for m, s7, curve, ref in test:
        q = _mapped_q(maps, m.handle, m.direction)
        pred["dh-mapping"].append(kin.dh_pose(q))
        q_c = q.copy()
        q_c[2] = _dh_of(curve, "curvature", m.slip).theta1                    # eq 5.8
        pred["dh-curvature"].append(kin.dh_pose(q_c))
        pts = curve[1:3].T * 1e-3
        kappa = kin.fit_arc(pts)
        pred["constant-curvature"].append(kin.arc_pose(kappa, s7 * 1e-3))
    free_rows = [m for m, *_ in test]
    tip = np.asarray(cal.model.forward(np.zeros(len(free_rows)), np.zeros(len(free_rows)),
                                       rest=online_rest(cal, free_rows)), dtype=float).reshape(-1, 3)
    tip[:, 0] += np.array([m.slip for m in free_rows])
    rt = cal.geometry.tip_length
    pred["prb3r"] = np.column_stack([tip[:, 0] - rt * np.cos(tip[:, 2]), tip[:, 1] - rt * np.sin(tip[:, 2]), tip[:, 2]])
    cmd = (f"{ctx.session_command(TRAIN_SEED)} and --seed {HELD_OUT_SEED}; catheter-slave calibrate; "
           "shared.models.kinematics (dh_from_shape, dh_pose, fit_arc, arc_pose) on the sessions' free-space frames")
    note = ("the simulated bench repeats itself exactly from session to session (no wear, no run-to-run offset "
            "as in the thesis' Fig. 4.5), which favours the mapped models")
    rows, figure = [], {}
    for name, key, label in MODELS:
        p = np.asarray(pred[name], dtype=float)
        err = p - refs
        rmse = [float(np.sqrt(np.mean(err[:, 0] ** 2)) * 1e3), float(np.sqrt(np.mean(err[:, 1] ** 2)) * 1e3),
                float(np.degrees(np.sqrt(np.mean(err[:, 2] ** 2))))]
        figure[name] = rmse
        for value, (q, unit) in zip(rmse, (("x", "mm"), ("y", "mm"), ("phi", "deg"))):
            t = thesis_value(f"table5_2_free_space_rmse.{key}.{q}_{unit}")
            rows.append(row(f"table-5.2/{name}/{q}_rmse_{unit}", f"{label}: RMSE of {'Φ' if q == 'phi' else q + '7'}, "
                            f"{len(test)} held-out frames, knob ≥ {MIN_HANDLE * 1e3:g} mm", t, value, unit,
                            {"max": ERROR_FACTOR * t}, f"{ERROR_FACTOR} × the thesis' value for this model", cmd,
                            note=note if name.startswith("dh-mapping") else None))
    _plot_5_2(ctx, figure)
    return rows


def _plot_5_2(ctx: Context, measured: dict[str, list[float]]) -> None:
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.2))
    names = [n for n, *_ in MODELS]
    for j, (q, unit) in enumerate((("x", "mm"), ("y", "mm"), ("phi", "deg"))):
        t = [thesis_value(f"table5_2_free_space_rmse.{key}.{q}_{unit}") for _, key, _ in MODELS]
        x = np.arange(len(names))
        ax[j].bar(x - 0.2, t, 0.4, label="thesis Table 5.2")
        ax[j].bar(x + 0.2, [measured[n][j] for n in names], 0.4, label="simulated bench")
        ax[j].set_xticks(x, names, rotation=20, fontsize=7)
        ax[j].set_ylabel(f"RMSE {q} ({unit})")
    ax[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(ctx.figure("table-5.2.png", "Table 5.2: free-space kinematic models, RMSE on held-out frames",
                           "table-5.2"), dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------ force ranges
def _study(ctx: Context) -> dict:
    """The force-index study (``python -m sim.calibration_session force-index``) on both catheters."""
    def compute() -> dict:
        from sim.calibration_session import EXPERIMENT_PLAN, SECOND_CATHETER, force_index_samples, force_index_study
        from sim.config import load_bench_config, with_overrides
        per, frames = _study_size(ctx)
        plan = replace(EXPERIMENT_PLAN, samples_per_handle=per)
        out = {}
        for name, overrides in (("catheter1", {}), ("catheter2", SECOND_CATHETER)):
            cfg = with_overrides(load_bench_config(), overrides)
            total = len(plan.loaded_handles_mm) * per
            samples = force_index_samples(cfg, plan, 0, lambda msg: ctx.progress(f"{name}: {msg}"), frames, "trace")
            assert len(samples) == total
            out[name] = force_index_study(samples, cfg.catheter.flex_length, cfg.catheter.tip_length)
        return out
    return ctx.memo("force-index", compute)


def _study_size(ctx: Context) -> tuple[int, int]:
    return (6, 2) if ctx.quick else (16, 4)


def _study_command(ctx: Context) -> str:
    per, frames = _study_size(ctx)
    return f"python -m sim.calibration_session force-index --samples-per-handle {per} --frames {frames} --json"


def _confusion(ctx: Context, item: str, name: str, key: str) -> list[dict]:
    res = _study(ctx)[name]
    P_t = np.array(thesis_value(f"{key}.P"))
    cmd = _study_command(ctx)
    rows = []
    for method, P, label in (("eq-5.10", np.array(res["confusion"]), "eq 5.10 curvature index λ_F, Gaussians (eq 5.11)"),
                             ("tip-compliance", np.array(res["compliance"]["confusion"]),
                              "tip-compliance index λ_C = |F̂|, Gaussians")):
        for i, lab in enumerate(("I", "S", "E")):
            t = float(P_t[i, i])
            rows.append(row(f"{item}/{method}/P_{lab}{lab}",
                            f"{label}: share of {lab} samples classified {lab} ({res['n']} samples, per range "
                            f"{res['n_per_range']}, 2-fold cross-validated)", t, float(P[i, i]), "fraction",
                            {"min": round(t - 0.10, 2)}, "within 10 points of the thesis' rate", cmd))
    _plot_confusion(ctx, item, name, P_t, np.array(res["confusion"]), np.array(res["compliance"]["confusion"]))
    return rows


def _plot_confusion(ctx: Context, item: str, name: str, *mats: np.ndarray) -> None:
    fig, ax = plt.subplots(1, 3, figsize=(9, 3))
    for a, P, title in zip(ax, mats, ("thesis", "bench: eq 5.10", "bench: tip compliance")):
        a.imshow(P, vmin=0, vmax=1, cmap="Blues")
        for i in range(3):
            for j in range(3):
                a.text(j, i, f"{P[i, j]:.2f}", ha="center", va="center", fontsize=8)
        a.set_xticks(range(3), ["I", "S", "E"])
        a.set_yticks(range(3), ["I", "S", "E"])
        a.set_xlabel("estimated")
        a.set_ylabel("true")
        a.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(ctx.figure(f"{item}.png", f"{item}: force-range confusion, {name} (rows: true range)", item), dpi=90)
    plt.close(fig)


def table_5_3(ctx: Context) -> list[dict]:
    return _confusion(ctx, "table-5.3", "catheter1", "table5_3_confusion_catheter1")


def table_5_4(ctx: Context) -> list[dict]:
    return _confusion(ctx, "table-5.4", "catheter2", "table5_4_confusion_catheter2")


def sec_5_5_3(ctx: Context) -> list[dict]:
    """§5.5.3: one curvature sensing point moved along the tip, and two points mixed by α."""
    cmd = _study_command(ctx)
    rows = []
    best_t = thesis_value("sensor_placement_ch5.single_point_best_cm") * 10.0
    rate1_t = thesis_value("sensor_placement_ch5.single_point_correct_frac_over")
    rate2_t = thesis_value("sensor_placement_ch5.two_points_correct_frac")
    for name in ("catheter1", "catheter2"):
        sp, tp = _study(ctx)[name]["single_point"], _study(ctx)[name]["two_points"]
        rows += [
            row(f"sec-5.5.3/{name}/single_point_rate", "correct force range from the best single sensing point",
                rate1_t, sp["best_rate"], "fraction", {"min": rate1_t},
                f"the thesis: more than {rate1_t:g} at its best point", cmd),
            row(f"sec-5.5.3/{name}/single_point_best_mm", "where the best single sensing point lies (arc length)",
                best_t, sp["best_mm"], "mm", {"min": 35.0},
                "in the distal part, where contact changes the shape most (the thesis: 45 mm of its 20-55 mm scan)",
                cmd),
            row(f"sec-5.5.3/{name}/two_point_rate", "correct force range from two points at 35 and 50 mm, best α",
                rate2_t, tp["best_rate"], "fraction", {"min": round(rate2_t - 0.10, 2)},
                f"within 10 points of the thesis' {rate2_t:g}", cmd,
                note=f"best α {tp['best_alpha']:.2f} (thesis {thesis_value('sensor_placement_ch5.alpha')})"),
        ]
    return rows


PRODUCERS = (
    ("table-5.2", table_5_2),
    ("table-5.3", table_5_3),
    ("table-5.4", table_5_4),
    ("sec-5.5.3", sec_5_5_3),
)
__all__ = ["PRODUCERS"]
