"""Chapter 6 on the simulated bench: Table 6.1 (frequency response), Fig. 6.11 (angle tracking
with eq 6.1), Table 6.2 / the FTI gain of motion synchronisation (Figs 6.14, 6.16), the
frequency step (Figs 6.15-6.16) and force estimation on moving tissue (Figs 6.17-6.18)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from shared.reference import thesis_value  # noqa: E402
from sim.identify import FIT_FREQS, TOL_DELAY, TOL_LW, TOL_RANGE, table6_1  # noqa: E402
from sim.reproduce.context import Context  # noqa: E402
from sim.reproduce.rows import band, row  # noqa: E402

FITTED = ("the bench's wire chain was identified against this column (sim/identify.py): agreement is by "
          "construction")


def table_6_1(ctx: Context) -> list[dict]:
    """Table 6.1: the knob swept sinusoidally over its full travel at the thesis' frequencies."""
    from sim.experiments import frequency_response
    from sim.scenarios.setup import default_bench
    table = [r for r in table6_1() if r["freq_hz"] in FIT_FREQS or not ctx.quick]
    freqs = [r["freq_hz"] for r in table]
    ctx.progress(f"frequency response at {len(freqs)} frequencies")
    sim = frequency_response(default_bench(), freqs)
    rows = []
    for tab, got in zip(table, sim):
        f = tab["freq_hz"]
        cmd = f"catheter-sim frequency-response --freq {f:g} --json"
        tag = f"table-6.1/{f:g}Hz"
        fitted = f in FIT_FREQS
        why = FITTED if fitted else "not fitted (the identification used 0.05-0.63 Hz)"
        rows.append(row(f"{tag}/delay_s", f"delay τ_d from the knob crossing 14 mm to the tip angle's mean, {f:g} Hz",
                        tab["delay_s"], got["delay_s"], "s", band(tab["delay_s"], TOL_DELAY),
                        f"±{TOL_DELAY:.0%} of the thesis' delay; {why}", cmd, fitted))
        rng_t = tab["phi_max_deg"] - tab["phi_min_deg"]
        rng_s = got["phi_max_deg"] - got["phi_min_deg"]
        rows.append(row(f"{tag}/phi_range_deg", f"tip-angle range Φmax − Φmin, {f:g} Hz", rng_t, rng_s, "deg",
                        band(rng_t, TOL_RANGE), f"±{TOL_RANGE:.0%} of the thesis' range; {why}", cmd, fitted,
                        note="Φmin/Φmax themselves are measured from a different axis on the thesis' bench"))
        rows.append(row(f"{tag}/loop_width_mm", f"width LW of the tip position loop, {f:g} Hz", tab["loop_width_mm"],
                        got["loop_width_mm"], "mm", band(tab["loop_width_mm"], TOL_LW),
                        f"±{TOL_LW:.0%} of the thesis' width; {why}", cmd, fitted))
        rows.append(row(f"{tag}/tip_freq_hz", f"tip frequency F_t, {f:g} Hz", tab["tip_freq_hz"], got["tip_freq_hz"],
                        "Hz", band(f, 0.05), "F_t ≈ F_a within 5 % of F_a (thesis §6.3.2); not fitted",
                        cmd))
    _plot_table_6_1(ctx, table, sim)
    return rows


def _plot_table_6_1(ctx: Context, table: list[dict], sim: list[dict]) -> None:
    f = [r["freq_hz"] for r in table]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.4))
    series = (("delay_s", "τ_d (s)", lambda r: r["delay_s"]),
              ("phi_range_deg", "Φmax − Φmin (°)", lambda r: r["phi_max_deg"] - r["phi_min_deg"]),
              ("loop_width_mm", "LW (mm)", lambda r: r["loop_width_mm"]))
    for a, (_, label, get) in zip(ax, series):
        a.plot(f, [get(r) for r in table], "o-", label="thesis Table 6.1")
        a.plot(f, [get(r) for r in sim], "s--", label="simulated bench")
        a.set_xlabel("actuation frequency F_a (Hz)")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[0].legend()
    fig.tight_layout()
    fig.savefig(ctx.figure("table-6.1.png", "Table 6.1: frequency response, thesis against the simulated bench "
                                            "(the bench's chain was fitted to these columns)", "table-6.1"), dpi=90)
    plt.close(fig)


def fig_6_11(ctx: Context) -> list[dict]:
    """Fig. 6.11: a 42° ± 10° tip-angle sinusoid with and without eq 6.1's delay compensation."""
    on, cmd_on, err_on = ctx.scenario("angle-track", {"compensation": True})
    off, cmd_off, err_off = ctx.scenario("angle-track", {"compensation": False})
    t_off = thesis_value("angle_tracking_ch6.rms_error_deg_uncompensated")
    t_on = thesis_value("angle_tracking_ch6.rms_error_deg_delay_compensated")
    m_on = on["rms_angle_error_deg"] if on else None
    m_off = off["rms_angle_error_deg"] if off else None
    note = "the thesis does not state its trajectory's frequency; the run uses 0.25 Hz"
    rows = [
        row("fig-6.11/compensated/rms_error_deg", "RMS tip-angle error with eq 6.1's delay compensation", t_on, m_on,
            "deg", {"max": 3.0}, "the thesis' 2.83° rounded up to 3°", cmd_on, note=note if not err_on else err_on),
        row("fig-6.11/uncompensated/rms_error_deg", "RMS tip-angle error without delay compensation", t_off, m_off,
            "deg", {"min": 5.0}, "without eq 6.1 the actuation delay leaves several degrees of error (thesis 12.71°)",
            cmd_off, note=note if not err_off else err_off),
        row("fig-6.11/improvement_ratio", "uncompensated / compensated RMS error", t_off / t_on,
            m_off / m_on if m_on and m_off else None, "ratio", {"min": 2.0},
            "compensation must at least halve the error (thesis ×4.5)", f"{cmd_off}; {cmd_on}"),
    ]
    return rows


FTI_CASES = (("fig-6.14a", 0.25), ("fig-6.14b", 0.37), ("fig-6.14c", 0.52))
"""Table 6.2's three sinusoid cases. The thesis shows three frequencies without naming them;
the runs spread them over its tested range (up to 0.65 Hz), 0.37 Hz being its Fig. 6.17 case."""


MIN_FTI_GAIN = 1.7
FTI_WHY = "at least the thesis' smallest gain (×1.72, Table 6.2), rounded down"


def eq_6_3(ctx: Context) -> list[dict]:
    """Table 6.2: FTI with motion synchronisation against a fixed handle (Figs 6.14, 6.16)."""
    ratios = thesis_value("table6_2_fti.ratio")
    rows = []
    cases = FTI_CASES if not ctx.quick else FTI_CASES[1:2]
    for (case, f), ratio in zip(FTI_CASES, ratios):
        if (case, f) not in cases:
            continue
        m, cmd, err = ctx.scenario("moving-wall", {"tissue.freq_hz": f})
        rows.append(row(f"eq-6.3/{case}/{f:g}Hz/fti_ratio",
                        f"FTI gain of force control with motion compensation over a fixed handle, 5 mm wall at {f:g} Hz",
                        ratio, m["fti_ratio"] if m else None, "ratio", {"min": MIN_FTI_GAIN},
                        FTI_WHY, cmd, note=err))
    if ctx.quick:             # the 60-s fixed-handle baseline of the frequency step: full runs only
        return rows
    m, cmd, err = ctx.scenario("freq-step", {"baseline": True})
    rows.append(row("eq-6.3/fig-6.16/fti_ratio", "FTI gain over a fixed handle, tissue 0.30 → 0.45 Hz (60 s)",
                    ratios[3], m["fti_ratio"] if m else None, "ratio", {"min": MIN_FTI_GAIN},
                    FTI_WHY, cmd, note=err))
    return rows


def _freq_step(ctx: Context) -> dict:
    """The frequency-step run's settings: the thesis' 60 s with the fixed-handle baseline in a
    full run (Table 6.2's last row shares the run); in a quick one 40 s, the step at 20 s (the
    estimate then has 20 s, nine cycles, to settle) and no baseline."""
    return {"duration_s": 40.0, "t_step_s": 20.0} if ctx.quick else {"baseline": True}


def fig_6_16(ctx: Context) -> list[dict]:
    """Figs 6.15-6.16: the tissue frequency steps; on-line re-estimation re-synchronises."""
    m, cmd, err = ctx.scenario("freq-step", _freq_step(ctx))
    lo, hi = thesis_value("moving_wall_ch6.frequency_resync_cycles")
    return [
        row("fig-6.16/resync_cycles", "cycles after a 0.30 → 0.45 Hz step until the frequency estimate stays within 3 %",
            hi, m["resync_cycles"] if m else None, "cycles", {"max": float(hi)},
            f"the thesis re-synchronises in {lo}-{hi} cycles", cmd, note=err),
        row("fig-6.16/freq_error_pct", "frequency estimate against the new frequency over the last 10 s", None,
            m["freq_error_pct"] if m else None, "%", {"max": 3.0}, "the resync criterion itself (3 %)", cmd, note=err),
    ]


def fig_6_17(ctx: Context) -> list[dict]:
    """Figs 6.17-6.18: the sensorless force estimate on moving tissue."""
    bound = thesis_value("fig6_17_18_force_moving.error_gf_below")
    a, cmd_a, err_a = ctx.scenario("moving-wall", {"tissue.freq_hz": 0.37})
    b, cmd_b, err_b = ctx.scenario("freq-step", _freq_step(ctx))
    why = f"the thesis' bound: estimation error below {bound} gf"
    return [
        row("fig-6.17/0.37Hz/force_est_rmse_gf", "Fig. 6.17: RMS error of the slave's force estimate, wall at 0.37 Hz",
            bound, a["force_est_rmse_gf"] if a else None, "gf", {"max": float(bound)}, why, cmd_a, note=err_a),
        row("fig-6.17/changing-frequency/force_est_rmse_gf",
            "Fig. 6.18: RMS error of the slave's force estimate, wall frequency 0.30 → 0.45 Hz", bound,
            b["force_est_rmse_gf"] if b else None, "gf", {"max": float(bound)}, why, cmd_b, note=err_b),
    ]


PRODUCERS = (
    ("table-6.1", table_6_1),
    ("fig-6.11", fig_6_11),
    ("eq-6.3", eq_6_3),
    ("fig-6.16", fig_6_16),
    ("fig-6.17", fig_6_17),
)
__all__ = ["PRODUCERS"]
