"""Chapter 2 on the simulated bench: Table 2.1 — the large-deflection beam with the
initial-curvature and the moment approach (§2.3.2), and the FE model, predicting the loaded tip
from the free tip angle and the measured force, against the bench's tip poses.

The samples are the held-out calibration session's force-deflection samples seen through the
camera (each pressed from its restored free shape, the force near the tip axis: the thesis'
dataset C); EI is the calibration's, fitted on the training session. The bench's catheter is
not a uniform beam (its pull wire bends a ramped profile, its body slips and turns in the
sheath), which is what these rows measure.
"""
from __future__ import annotations

import numpy as np

from shared.models import beam, fem
from shared.reference import thesis_value
from sim.reproduce.context import HELD_OUT_SEED, TRAIN_SEED, Context
from sim.reproduce.rows import row

ERROR_FACTOR = 1.5
"""Error rows pass within this multiple of the thesis' worst dataset."""
APPROACHES = (("curvature", 0, "initial-curvature approach"), ("moment", 1, "moment approach"), ("fem", 2, "FE model"))


def _predict(approach: str, length: float, ei: float, tip: float, phi_free: float, f: np.ndarray) -> np.ndarray:
    if approach == "fem":
        k0 = phi_free / length
        return fem.tip_pose(length, ei, f[0], f[1], kappa0=k0, rigid_tip=tip) - fem.tip_pose(length, ei, kappa0=k0,
                                                                                            rigid_tip=tip)
    loaded = beam.bent_tip_pose(length, ei, phi_free, f[0], f[1], approach=approach, rigid_tip=tip)
    return loaded - beam.bent_tip_pose(length, ei, phi_free, approach=approach, rigid_tip=tip)


def table_2_1(ctx: Context) -> list[dict]:
    from slave.calibrate import free_poses, tip_poses
    cal, _ = ctx.calibration()
    _, loaded = ctx.measured(HELD_OUT_SEED)
    L, rt, ei = cal.geometry.flex_length, cal.geometry.tip_length, cal.ei
    free = free_poses(loaded)
    tips = tip_poses(loaded)
    measured_delta = tips - free
    cmd = (f"{ctx.session_command(TRAIN_SEED)} and --seed {HELD_OUT_SEED}; catheter-slave calibrate (EI); "
           "shared.models.beam.bent_tip_pose / shared.models.fem.tip_pose on the held-out loaded samples")
    rows = []
    for approach, col, label in APPROACHES:
        ctx.progress(f"Table 2.1: {label} on {len(loaded)} samples")
        errs, failed = [], 0
        for m, f0, dm in zip(loaded, free, measured_delta):
            if not np.isfinite(f0).all():
                failed += 1
                continue
            try:
                d = _predict(approach, L, ei, rt, float(f0[2]), np.asarray(m.force, float))
            except ValueError:
                failed += 1                       # no stable equilibrium: counted, not dropped
                continue
            errs.append([d[2] - dm[2], d[0] - dm[0], d[1] - dm[1]])
        e = np.array(errs) if errs else np.full((1, 3), np.nan)
        rmse = np.sqrt(np.mean(e ** 2, axis=0))
        note = (f"{len(errs)} of {len(loaded)} samples solved" + (f"; {failed} without a stable solution" if failed else "")
                + "; the bench's catheter turns and slips in its sheath under load, which a beam clamped at the "
                "base point does not model (the PRB of Table 3.2 takes it into its fitted stiffnesses)")
        for k, (key, unit, scale) in enumerate((("phi_rad", "rad", 1.0), ("dx_mm", "mm", 1e3), ("dy_mm", "mm", 1e3))):
            per_set = thesis_value(f"table2_1_beam_vs_fem_rmse.{key}")
            worst = max(per_set[d][col] for d in "ABC")
            rows.append(row(f"table-2.1/{approach}/{key.replace('_', '_rmse_', 1)}",
                            f"{label}: RMSE of {'the loaded tip angle' if k == 0 else 'the tip deflection δ' + key[1]}",
                            per_set["C"][col], float(rmse[k] * scale), unit, {"max": ERROR_FACTOR * worst},
                            f"{ERROR_FACTOR} × the thesis' worst dataset ({worst:g} {unit}); thesis value: dataset C "
                            "(loads near the tip axis, as here)", cmd, note=note))
        rows.append(row(f"table-2.1/{approach}/solved_frac", f"{label}: share of samples with a stable solution", None,
                        len(errs) / max(len(loaded), 1), "fraction", {"min": 0.95},
                        "a model that cannot answer is counted as a failure", cmd))
    return rows


PRODUCERS = (("table-2.1", table_2_1),)
__all__ = ["PRODUCERS"]
