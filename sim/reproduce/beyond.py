"""Rows beyond the thesis: motion compensation at heart rate (``catheter-sim limits``), the
force read on line from the whole visible shape on a tilted wall, and the hardware path
(``catheter-sim demo --hardware`` against the device emulators). Each calls the real command or
setting; where the project does not provide it yet, the row says so and is not measured."""
from __future__ import annotations

from sim.reproduce.context import Context
from sim.reproduce.rows import row, unavailable

HEART_RATES_HZ = (1.0, 1.5)


def heart_rate(ctx: Context) -> list[dict]:
    """Compensated force ripple on a cardiac-rate sinusoid against the oracle bound."""
    freqs = HEART_RATES_HZ[:1] if ctx.quick else HEART_RATES_HZ
    png = ctx.out / "beyond-heart-rate.png"
    args = ["limits", "--freq", *[f"{f:g}" for f in freqs], *(["--quick"] if ctx.quick else []), "--png", str(png), "--json"]
    out, cmd, err = ctx.command(args)
    if out is not None and png.is_file():
        ctx.figure(png.name, "Beyond the thesis: force ripple against heart rate — the actuator's limit, the PID alone, "
                             "with compensation (catheter-sim limits)", "beyond")
    rows = []
    why = "within 1.5 × the oracle bound of what the bench can reach within the slave's limits"
    for f in freqs:
        rid = f"beyond/heart-rate/{f:g}Hz/compensated_over_oracle"
        what = f"force RMS error with compensation over the oracle bound, wall at {f:g} Hz"
        rec = None
        if out is not None:
            rec = next((r for r in out.get("rows", []) if abs(float(r.get("freq_hz", -1)) - f) < 1e-9), None)
        if rec is None or not rec.get("oracle_rms_gf"):
            rows.append(unavailable(rid, what, None, "ratio", {"max": 1.5}, why, cmd,
                                    err or "catheter-sim limits gave no row for this frequency"))
            continue
        rows.append(row(rid, what, None, rec["compensated_rms_gf"] / rec["oracle_rms_gf"], "ratio", {"max": 1.5},
                        why, cmd))
        rows.append(row(f"beyond/heart-rate/{f:g}Hz/compensated_over_pid", "the same against the PID alone", None,
                        rec["compensated_rms_gf"] / rec["pid_rms_gf"] if rec.get("pid_rms_gf") else None, "ratio",
                        {"max": 1.0}, "compensation must not make the ripple worse than no compensation", cmd))
    return rows


def shape_force(ctx: Context) -> list[dict]:
    """On-line force from the whole shape in every rendered frame, wall tilted 20° from the tip's path."""
    settings = {"setpoint_gf": 25.0, "feedback": "estimated", "vision": True, "tissue.tilt_deg": 20.0}
    m, cmd, err = ctx.scenario("static-wall", settings)
    rows = []
    for key, unit, tol, why in (("force_est_rmse_gf", "gf", {"max": 1.0}, "1 gf over the contact window"),
                                ("force_est_valid_frac", "fraction", {"min": 0.95},
                                 "a valid estimate ≥ 95 % of contact time (invalid ones are counted, not dropped)")):
        rid = f"beyond/shape-force/tilt20/{key}"
        what = f"{key} of the slave's on-line estimate at 25 gf, wall tilted 20°, rendered frames"
        if m is None or m.get(key) is None:
            rows.append(unavailable(rid, what, None, unit, tol, why, cmd,
                                    err or f"the scenario does not report {key} yet"))
        else:
            rows.append(row(rid, what, None, m[key], unit, tol, why, cmd))
    return rows


HARDWARE_TISSUE_HZ = 1.0


def hardware(ctx: Context) -> list[dict]:
    """The slave process on its drivers against the emulated devices (the hardware dry run):
    the demo's estimates, its link and its faults."""
    out, cmd, err = ctx.command(["demo", "--hardware", "--duration", "20" if ctx.quick else "60",
                                 "--tissue-freq-hz", f"{HARDWARE_TISSUE_HZ:g}", "--json"])
    f = out.get("freq_est_hz") if out else None
    faults = out.get("faults") if out else None
    values = {
        "force_est_rmse_gf": (out or {}).get("force_est_rmse_gf"),
        "freq_error_pct": None if f is None else abs(f - HARDWARE_TISSUE_HZ) / HARDWARE_TISSUE_HZ * 100.0,
        "measured_gaps": (out or {}).get("measured_gaps"),
        "faults": None if faults is None else len(faults),
    }
    specs = (("force_est_rmse_gf", "gf", {"max": 3.0}, "the sensorless estimate within 3 gf RMS of the force sensor"),
             ("freq_error_pct", "%", {"max": 3.0}, f"the tissue frequency ({HARDWARE_TISSUE_HZ:g} Hz) within 3 %"),
             ("measured_gaps", "messages", {"max": 0.0},
              "no slave/measured message lost to the session (one lost on the link is fetched back from "
              "the slave's history and counted in measured_recovered)"),
             ("faults", "faults", {"max": 0.0}, "no fault latched in the session"))
    rows = []
    for key, unit, tol, why in specs:
        rid = f"beyond/hardware/{key}"
        what = f"{key} of `catheter-sim demo --hardware` (drivers over pty, UDP and an MJPEG stream, against the emulators)"
        if values[key] is None:
            rows.append(unavailable(rid, what, None, unit, tol, why, cmd, err or f"no {key} in the demo's output"))
        else:
            rows.append(row(rid, what, None, values[key], unit, tol, why, cmd,
                            note=f"faults: {', '.join(faults)}" if key == "faults" and faults else None))
    return rows


PRODUCERS = (
    ("beyond/heart-rate", heart_rate),
    ("beyond/shape-force", shape_force),
    ("beyond/hardware", hardware),
)
