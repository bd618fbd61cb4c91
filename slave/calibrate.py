"""Catheter calibration from a recorded calibration session.

The session (format in docs/calibration.md and ``sim/calibration_session.py``; the simulator records one,
a bench log can be written in the same form) holds a free-space handle sweep and
force-deflection samples with camera frames. From it:

1. *Vision*: every frame through ``track_markers`` (tip pose: the distal end of the rigid tip,
   extrapolated from the markers along their direction) and ``extract_centerline`` (mean
   curvature of the force-index window, and the curvature profile).
2. *Handle → angle map* (eq 3.12 form, ``HandleAngleMap.fit``), one branch per direction.
3. *EI and the tip compliance* (``fit_tip_compliance``, ``slave.vision.tip_compliance``): the
   tip pose change between each loaded sample's free and loaded frame is the body's slip and
   rotation in the sheath plus its bending (1/EI) under the measured force; the three
   compliances are a linear least-squares fit, and they turn the pose change of a frame into
   |F̂|, the force index classified per range (its Gaussians go in the file). The file's EI is
   this one. Reported beside it, the curvature moment balance (``fit_ei``): in a loaded sample
   the bending moment at arc length s is EI·(κ_c(s) − κ_fs(s)) (eq 2.4, κ_fs the free shape at
   the same handle state, read at the same material point), equal to the moment of the tip
   force about that point, (P − r(s)) × F; it reads low, because the change of curvature a
   contact makes is below the error of curvature read from a frame.
4. *PRB 3R* (``fit_prb``). Tip poses are taken from the catheter's own base: the body slides
   in the sheath (it retracts as the wire shortens it, thesis §6.2), which the frame shows as a
   change of the visible length from the base point to the tip end (against the first
   free-space frame, the relaxed catheter at knob 0); x is corrected by that slip.
   a. The §3.4 search (``prb3r.optimize``) on rows (fx, fy, mz, x, y, φ) with the actuation as
      a tip moment (``PRB3R.actuation_moment`` of each sample's measured free angle, the fit
      repeated until moment and stiffnesses agree): the starting point.
   b. The actuation as *rest angles*: each loaded sample's chain is bent about the inverse
      kinematics of its own free frame, and γ, k_θ are fitted to the loaded tip poses. A tip
      moment bends every joint in fixed ratios, so its free shapes are scaled copies of one
      another; the catheter's are not (the pull wire's friction changes how the bend is shared
      along the section as the knob goes in, and shares it otherwise on release than on
      push), and one chain fitted to free and loaded poses with a tip moment misses the
      simulated tips by ~1.5 mm RMS, 3.4 mm at 94° of bend.
   c. The free configuration of each knob branch (``fit_rest_table``): the rest angles of the
      sweep's free shapes against their tip angles, stored in the file (``prb.rest``); on line
      the handle map's free angle reads the rest angles from it.
5. *Free-space curvature reference*: window-mean curvature of the free frames against handle.
6. *Force-index Gaussians* (eq 5.10, §5.4): λ of each loaded sample against the reference.
7. *Force gain* (``fit_force_gain``): the factor on the PRB's sensorless force that matches the
   force sensor on the sliding presses, each row's free angle predicted as the slave predicts
   it on line (``press_free_angles``).

``calibrate_session(path)`` returns the ``shared.calibration.Calibration`` and a report of the
fit quality (JSON-ready).
"""
from __future__ import annotations

import json
import math
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from shared.calibration import (FORCE_GAIN_RANGE, Calibration, CurvatureReference, DelayTable, FreeTipTable,
                                Geometry, PRBParams, ResponseParams, RestTable, TipComplianceModel)
from shared.models import prb3r
from shared.models.maps import HandleAngleMap, HysteresisMap
from shared.units import GF
from slave.estimation.model import CatheterModel
from slave.estimation.response import HandleResponse
from slave.estimation.strain import FIBRE_NAMES, fit_strain_sweep
from slave.vision.centerline import Centerline, extract_centerline_detailed
from slave.vision.force_index import (LABELS, WINDOW_MM, ForceRangeClassifier, confusion_matrix, force_index,
                                      force_range_of_newtons, window_mean_curvature)
from slave.vision.markers import track_markers_detailed
from slave.vision.tip_compliance import ShapeView, compliance_basis, fit_force_ranges

SESSION_FORMAT = "catheter-calibration-session"
SESSION_VERSION = 2
SESSION_VERSIONS = (1, 2)
EI_WINDOW_MM = (22.0, 55.0)
"""Arc-length range (mm) used for the EI moment balance: the mid-section, away from the base
(where the body may slip in the sheath) and from the rigid tip."""
PRB_ITERATIONS = 4

Progress = Callable[[int, int, str], None]


# ------------------------------------------------------------------------- session input

@dataclass(frozen=True)
class Measured:
    """One session sample after vision. Tip pose in m, rad; curvatures in 1/m."""

    handle: float
    direction: str
    tip: np.ndarray
    window_kappa: float | None
    force: np.ndarray | None = None
    free_window_kappa: float | None = None
    free_tip: np.ndarray | None = None
    shape: Centerline | None = None
    free_shape: Centerline | None = None
    slip: float = 0.0
    """Axial slip of the catheter in the sheath (m, < 0: retracted): the change of the visible
    arc length from the base point to the tip end since the session's first frame (the
    relaxed catheter, knob at rest)."""
    free_slip: float = 0.0
    """The same for the loaded sample's free-space frame, m."""
    t: float = math.nan
    """When the row was read (session clock, s; NaN where the session gives no time)."""


def _require(d: dict, key: str, where: str):
    if not isinstance(d, dict) or key not in d:
        raise ValueError(f"{where}.{key} is missing")
    return d[key]


def _number(v, where: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{where} must be a finite{' positive' if positive else ''} number, got {v!r}")
    return float(v)


def _vector(v, n: int, where: str) -> np.ndarray:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ValueError(f"{where} must be a list of {n} numbers, got {v!r}")
    return np.array([_number(x, f"{where}[{i}]") for i, x in enumerate(v)])


def load_session(path: str | Path) -> dict:
    """Read and check a session file's structure (ValueError naming the offending key)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON ({exc})") from None
    where = "session"
    if not isinstance(data, dict) or data.get("format") != SESSION_FORMAT:
        raise ValueError(f"{p}: not a calibration session (format must be {SESSION_FORMAT!r})")
    if data.get("version") not in SESSION_VERSIONS or isinstance(data.get("version"), bool):
        raise ValueError(f"{p}: unsupported session version {data.get('version')!r} "
                         f"(this code reads {', '.join(map(str, SESSION_VERSIONS))})")
    geo = _require(data, "geometry", where)
    for k in ("flex_length", "tip_length", "diameter"):
        _number(_require(geo, k, f"{where}.geometry"), f"{where}.geometry.{k}", positive=(k != "tip_length"))
    _vector(_require(geo, "marker_offsets", f"{where}.geometry"), 2, f"{where}.geometry.marker_offsets")
    cam = _require(data, "camera", where)
    _number(_require(cam, "mm_per_px", f"{where}.camera"), f"{where}.camera.mm_per_px", positive=True)
    _vector(_require(cam, "base_px", f"{where}.camera"), 2, f"{where}.camera.base_px")
    for section in ("free_space", "loaded"):
        rows = _require(data, section, where)
        if not isinstance(rows, list):
            raise ValueError(f"{where}.{section} must be a list")
        for i, row in enumerate(rows):
            w = f"{where}.{section}[{i}]"
            _number(_require(row, "handle", w), f"{w}.handle")
            if row.get("direction", "push") not in ("push", "pull"):
                raise ValueError(f"{w}.direction must be 'push' or 'pull', got {row.get('direction')!r}")
            if "frame" not in row and "tip" not in row:
                raise ValueError(f"{w} needs a 'frame' or a measured 'tip'")
            if section == "loaded":
                _vector(_require(row, "force", w), 2, f"{w}.force")
                if "frame" in row and "free_frame" not in row:
                    raise ValueError(f"{w}.free_frame is missing (the free-space frame at the same handle)")
    rec = data.get("response_record")
    if rec is not None:
        w = f"{where}.response_record"
        n = len(_require(rec, "t", w)) if isinstance(rec.get("t"), list) else -1
        for k in ("t", "handle", "tip"):
            v = _require(rec, k, w)
            if not isinstance(v, list) or len(v) != n:
                raise ValueError(f"{w}.{k} must be a list as long as {w}.t")
        if n < 20:
            raise ValueError(f"{w} needs at least 20 frames, got {n}")
        for i, seg in enumerate(_require(rec, "segments", w)):
            for k in ("freq_hz", "t0", "t1"):
                _number(_require(seg, k, f"{w}.segments[{i}]"), f"{w}.segments[{i}].{k}", positive=(k == "freq_hz"))
    for i, press in enumerate(data.get("wall_presses") or []):
        w = f"{where}.wall_presses[{i}]"
        _vector(_require(press, "normal", w), 2, f"{w}.normal")
        for j, row in enumerate(_require(press, "rows", w)):
            _number(_require(row, "handle", f"{w}.rows[{j}]"), f"{w}.rows[{j}].handle")
            _vector(_require(row, "force", f"{w}.rows[{j}]"), 2, f"{w}.rows[{j}].force")
            if "t" in row:
                _number(row["t"], f"{w}.rows[{j}].t")
                prev = press["rows"][j - 1] if j else None
                if prev is not None and "t" in prev and not row["t"] > prev["t"]:
                    raise ValueError(f"{w}.rows[{j}].t must be later than rows[{j - 1}].t (the rows in the order "
                                     f"they were read), got {row['t']!r} after {prev['t']!r}")
            if "frame" not in row and "tip" not in row:
                raise ValueError(f"{w}.rows[{j}] needs a 'frame' or a measured 'tip'")
        for j, ref in enumerate(press.get("unloaded") or []):
            _number(_require(ref, "t", f"{w}.unloaded[{j}]"), f"{w}.unloaded[{j}].t")
            _vector(_require(ref, "force", f"{w}.unloaded[{j}]"), 2, f"{w}.unloaded[{j}].force")
    if len(data["free_space"]) < 4:
        raise ValueError(f"{where}.free_space needs at least 4 samples for the handle map, got {len(data['free_space'])}")
    data["_dir"] = str(p.parent)
    return data


def _read_frame(session: dict, rel: str, where: str) -> np.ndarray:
    path = Path(session["_dir"]) / rel
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{where}: cannot read frame {path}")
    return img


def _see(session: dict, rel: str, where: str) -> tuple[np.ndarray, Centerline]:
    img = _read_frame(session, rel, where)
    cam, geo = session["camera"], session["geometry"]
    track = track_markers_detailed(img, cam["mm_per_px"], cam["base_px"])
    if not track.ok:
        raise ValueError(f"{where}: markers not found in {rel} ({track.reason.value})")
    shape = extract_centerline_detailed(img, cam["mm_per_px"], cam["base_px"])
    return track.tip_pose(geo["tip_length"], geo["marker_offsets"][1]), shape


def _window(shape: Centerline, window_mm) -> float:
    return window_mean_curvature(shape.s_mm, shape.curvature_per_mm, window_mm) * 1e3     # 1/mm -> 1/m


def measure_session(session: dict, window_mm=WINDOW_MM, progress: Progress | None = None) -> tuple[list, list]:
    """Vision on every sample: (free-space samples, loaded samples) as ``Measured``."""
    free_rows, loaded_rows = session["free_space"], session["loaded"]
    total = len(free_rows) + len(loaded_rows)
    free, loaded = [], []
    ref_length = None
    for i, row in enumerate(free_rows):
        where = f"session.free_space[{i}]"
        if "frame" in row:
            tip, shape = _see(session, row["frame"], where)
            kappa = _window(shape, window_mm)
        else:
            tip, shape, kappa = _vector(row["tip"], 3, f"{where}.tip"), None, row.get("curvature_window_mean")
        if i == 0:
            ref_length = None if shape is None else shape.length_mm * 1e-3
        slip = 0.0 if shape is None or ref_length is None else shape.length_mm * 1e-3 - ref_length
        free.append(Measured(float(row["handle"]), row.get("direction", "push"), tip, kappa, shape=shape, slip=slip))
        if progress:
            progress(i + 1, total, "vision")
    for i, row in enumerate(loaded_rows):
        where = f"session.loaded[{i}]"
        if "frame" in row:
            tip, shape = _see(session, row["frame"], where)
            free_tip, free_shape = _see(session, row["free_frame"], f"{where}.free_frame")
            ref = shape.length_mm * 1e-3 if ref_length is None else ref_length
            m = Measured(float(row["handle"]), row.get("direction", "push"), tip, _window(shape, window_mm),
                         np.asarray(row["force"], dtype=float), _window(free_shape, window_mm), free_tip,
                         shape, free_shape, shape.length_mm * 1e-3 - ref, free_shape.length_mm * 1e-3 - ref)
        else:
            m = Measured(float(row["handle"]), row.get("direction", "push"), _vector(row["tip"], 3, f"{where}.tip"),
                         row.get("curvature_window_mean"), np.asarray(row["force"], dtype=float),
                         row.get("free_curvature_window_mean"))
        loaded.append(m)
        if progress:
            progress(len(free_rows) + i + 1, total, "vision")
    return free, loaded


@dataclass(frozen=True)
class Press:
    """One sliding press after vision: the wall's normal (rad, as the set-up gives it) and its
    settled rows (``Measured`` with the force, no free frame)."""

    normal: float
    rows: list[Measured]


def sweep_free_pose(free: list[Measured], phi_free: float) -> np.ndarray:
    """The free pose (x from the slipped base, y, φ; m, rad) the push branch of the sweep shows
    at free angle ``phi_free`` (rad), interpolated between its frames: the free frame of a row
    pressed on a wall, which has none of its own."""
    rows = sorted((m for m in free if m.direction == "push" and m.force is None), key=lambda m: m.tip[2])
    phi = np.array([m.tip[2] for m in rows])
    keep = np.concatenate([[True], np.diff(phi) > 1e-6])
    pose = np.array([(m.tip[0] - m.slip, m.tip[1], m.tip[2]) for m in rows])[keep]
    return np.array([np.interp(phi_free, pose[:, 2], pose[:, i]) for i in (0, 1)] + [phi_free])


def sensor_drift(press: dict) -> Callable[[dict], np.ndarray]:
    """What the force sensor's bias had drifted by (N, in the rows' sign) at a press row: the
    press's ``unloaded`` readings (tip off the wall) interpolated linearly in time to the row's
    ``t``, held at the ends. Zero for a press or row without them (fitted as the sensor read it)."""
    refs = sorted(press.get("unloaded") or [], key=lambda r: float(r["t"]))
    if not refs:
        return lambda row: np.zeros(2)
    t = np.array([float(r["t"]) for r in refs])
    f = np.array([r["force"] for r in refs], dtype=float)

    def at(row: dict) -> np.ndarray:
        if "t" not in row:
            return np.zeros(2)
        return np.array([np.interp(float(row["t"]), t, f[:, k]) for k in (0, 1)])
    return at


def measure_presses(session: dict, free: list[Measured], hmap: HysteresisMap,
                    progress: Progress | None = None) -> list[Press]:
    """Vision on the sliding presses' frames (slip against the sweep's first frame); each row's
    free frame is the sweep's push branch at the handle map's angle (``sweep_free_pose``); each
    row's force less the sensor's drift (``sensor_drift``)."""
    ref = free[0].shape.length_mm * 1e-3 if free and free[0].shape is not None else None
    presses = session.get("wall_presses") or []
    total = sum(len(p["rows"]) for p in presses)
    out, done = [], 0
    for i, press in enumerate(presses):
        rows = []
        drift = sensor_drift(press)
        for j, row in enumerate(press["rows"]):
            where = f"session.wall_presses[{i}].rows[{j}]"
            force = np.asarray(row["force"], dtype=float) - drift(row)
            stamp = float(row["t"]) if "t" in row else math.nan
            if "frame" in row:
                tip, shape = _see(session, row["frame"], where)
                slip = 0.0 if ref is None else shape.length_mm * 1e-3 - ref
                direction = row.get("direction", "push")
                free_tip = sweep_free_pose(free, float(hmap.angle(float(row["handle"]), direction)))
                rows.append(Measured(float(row["handle"]), direction, tip, _window(shape, WINDOW_MM),
                                     force, free_tip=free_tip, shape=shape, slip=slip, t=stamp))
            else:
                rows.append(Measured(float(row["handle"]), row.get("direction", "push"),
                                     _vector(row["tip"], 3, f"{where}.tip"), None, force, t=stamp))
            done += 1
            if progress:
                progress(done, total, "presses")
        nx, ny = press["normal"]
        out.append(Press(math.atan2(ny, nx), rows))
    return out


# ------------------------------------------------------------------------- the fits

HANDLE_MAP_D0_GRID = (0.5e-3, 1e-3, 1.5e-3, 2e-3, 3e-3, 4e-3, 5e-3)
"""Offsets d0 (m) of the eq 3.12 form tried per branch (the pull branch is roughly the push
branch shifted by the play, which one shared d0 = 1 mm cannot follow)."""
PLAY_EXIT_RAD = math.radians(2.0)
"""After the knob reverses at full travel the tip holds its angle until the play is taken up:
the pull branch starts where the angle has fallen this far below the top."""


def _best_branch(handle: np.ndarray, angle: np.ndarray) -> HandleAngleMap:
    fits = []
    for d0 in HANDLE_MAP_D0_GRID:
        try:
            fits.append(HandleAngleMap.fit(handle, angle, d0))
        except ValueError:
            continue
    if not fits:
        raise ValueError("session.free_space: no eq 3.12 fit for a branch of the handle map")
    return min(fits, key=lambda m: m.report.rmse if m.report else math.inf)


def fit_handle_map(free: list[Measured]) -> HysteresisMap:
    """Eq 3.12 map per knob direction from the free-space tip angles (the hysteresis map): each
    branch with its own offset d0; the pull branch without the steps still in the play."""
    branches = {}
    for direction in ("push", "pull"):
        rows = [m for m in free if m.direction == direction]
        if direction == "pull" and rows:
            top = max(m.tip[2] for m in free)
            rows = [m for m in rows if m.tip[2] < top - PLAY_EXIT_RAD]
        if len(rows) >= 4:
            branches[direction] = _best_branch(np.array([m.handle for m in rows]), np.array([m.tip[2] for m in rows]))
    if not branches:
        raise ValueError("session.free_space: need at least 4 samples of one direction for the handle map")
    if len(branches) == 1:
        return HysteresisMap.single(next(iter(branches.values())))
    return HysteresisMap(push=branches["push"], pull=branches["pull"])


def play_angles(hmap: HysteresisMap, d_eff: np.ndarray, phi0: float) -> np.ndarray:
    """Free-space angles (rad) along an effective-handle record (m), from angle ``phi0`` (rad):
    the hysteresis map followed as a play operator, as the slave follows it on line (each
    branch beyond the knob range it was fitted on extended by its own law: the pull branch is
    never reached near the top of the travel, where it only bounds the play)."""
    out = np.empty(len(d_eff))
    phi = phi0
    for i, d in enumerate(d_eff):
        phi = float(hmap.step(float(d), phi))
        out[i] = phi
    return out


def fit_response(session: dict, hmap: HysteresisMap) -> ResponseParams | None:
    """The lag/creep/tip-lag response (``HandleResponse.fit``) of the whole free-space
    frequency-sweep record through the hysteresis map; None without a record."""
    rec = session.get("response_record")
    if rec is None:
        return None
    t, d = np.asarray(rec["t"], dtype=float), np.asarray(rec["handle"], dtype=float)
    phi = np.asarray(rec["tip"], dtype=float)[:, 2]
    r = HandleResponse.fit(t, d, phi, lambda de: play_angles(hmap, de, float(phi[0])))
    return ResponseParams(r.lag_s, r.creep_frac, r.creep_s, r.dead_time_s, r.fit_rmse, r.tip_lag_s)


DRAG_RATE_FRAMES = 9
"""Frames of the local quadratic (Savitzky-Golay) that differentiates the tracked free tip
angle in the wire-drag fit (0.3 s at 30 fps: the camera's angle noise, not the sinusoids)."""


def drag_shape(model: CatheterModel, phi: float) -> np.ndarray:
    """The wire drag's redistribution of the bend on the PRB chain, per unit of τ·Φ̇ (3,; sums
    to 0): the wire slides at r·Φ̇·(1 − C(s)) at arc length s (C the share of the bend proximal
    of s, anchored at the tip), so its tension falls by the drag integrated from the base,
    ∝ G(s) = ∫₀ˢ (1 − C) ds′, and each joint's bend by its share w_i times (g_i − ḡ), g = G/L,
    ḡ = Σ w_i g_i; the rest angles move by −τ·Φ̇·w_i (g_i − ḡ). ``w`` is the free
    configuration's at tip angle ``phi`` (rad), the joints where the PRB's links put them."""
    gamma = np.asarray(model.prb.gamma, dtype=float)
    length = float(model.prb.length)
    s_joint = np.cumsum(gamma)[:3] * length
    rest = np.asarray(model.free_configuration(phi), dtype=float)
    w = rest / rest.sum()
    c = np.cumsum(w) - 0.5 * w
    g = np.concatenate([[s_joint[0]], s_joint[0] + np.cumsum(0.5 * ((1 - c[1:]) + (1 - c[:-1])) * np.diff(s_joint))])
    g = g / length
    return w * (g - np.sum(w * g))


def fit_wire_drag(session: dict, model: CatheterModel) -> tuple[tuple[float, float, float] | None, dict]:
    """The wire's viscous drag (``PRBParams.drag``, s) from the free-space frequency record:
    during the sinusoids the tracked tip strays from the pose of the free configuration at its
    own tip angle in proportion to that angle's rate Φ̇ (the bend moved toward the base while
    the knob pulls, toward the tip while it releases). One time constant τ is fitted by least
    squares along ``drag_shape``, the drag being −τ·shape, beside what else moves the tracked
    tip without changing its shape: the body's slip in the sheath along x (an offset, the
    shortening in proportion to the effective knob, the sheath play's offset with the direction
    of motion) and an offset of y per direction. Returns (drag or None, report); None without
    a record, or when the fit finds no drag (τ ≤ 0)."""
    rec = session.get("response_record")
    if rec is None:
        return None, {"why": "no frequency-sweep record"}
    from scipy.signal import savgol_filter
    t = np.asarray(rec["t"], dtype=float)
    d = np.asarray(rec["handle"], dtype=float)
    tip = np.asarray(rec["tip"], dtype=float)
    if len(t) < 3 * DRAG_RATE_FRAMES or not np.all(np.diff(t) > 0):
        return None, {"why": "record too short or not in time order"}
    dt = float(np.median(np.diff(t)))
    eff = model.response.simulate(t, d)  # the effective knob each frame saw, dead time included as on line
    ok = np.isfinite(tip).all(axis=1)
    phi = np.interp(t, t[ok], tip[ok, 2])
    rate = savgol_filter(phi, DRAG_RATE_FRAMES, 2, deriv=1, delta=dt)
    shape = drag_shape(model, float(np.median(phi[ok])))
    eps = 1e-3
    rows, ys = [], []
    for k in np.flatnonzero(ok):
        rest = np.asarray(model.free_configuration(phi[k], float(eff[k])), dtype=float)
        pose = np.asarray(model.prb.pose(rest), dtype=float)
        dpose = (np.asarray(model.prb.pose(rest - eps * shape)) - np.asarray(model.prb.pose(rest + eps * shape))) / (2 * eps)
        sgn = float(np.sign(rate[k]))
        rows.append([dpose[0] * rate[k], 1.0, eff[k], sgn, 0.0, 0.0])
        ys.append(tip[k, 0] - pose[0])
        rows.append([dpose[1] * rate[k], 0.0, 0.0, 0.0, 1.0, sgn])
        ys.append(tip[k, 1] - pose[1])
    A, y = np.array(rows), np.array(ys)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    without, *_ = np.linalg.lstsq(A[:, 1:], y, rcond=None)
    tau = float(coef[0])
    report = {"tau_s": tau, "frames": int(ok.sum()),
              "max_rate_deg_s": float(np.degrees(np.max(np.abs(rate[ok])))),
              "tip_rmse_mm": float(np.sqrt(np.mean((y - A @ coef) ** 2)) * 1e3),
              "tip_rmse_without_mm": float(np.sqrt(np.mean((y - A[:, 1:] @ without) ** 2)) * 1e3)}
    if not tau > 0:
        return None, {**report, "why": "no drag found (τ ≤ 0)"}
    drag = -tau * shape
    report["drag"] = drag.tolist()
    return (float(drag[0]), float(drag[1]), float(drag[2])), report


def _sine(t: np.ndarray, y: np.ndarray, freq_hz: float) -> tuple[float, float]:
    """Amplitude and phase (rad) of the ``freq_hz`` sinusoid in y(t), least squares with an offset
    and a linear drift."""
    w = 2 * math.pi * freq_hz
    A = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t), t - t.mean()])
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(math.hypot(c[0], c[1])), float(math.atan2(c[1], c[0]))


DELAY_TIP_AMPLITUDE_MIN_RAD = math.radians(1.0)
"""A sinusoid that moves the tip less than this (amplitude, rad) gives no delay: the knob's
motion is lost in the play (at high frequency the stage's speed and acceleration limits keep
its amplitude small), and the phase of what is left is the camera's noise."""


def fit_delay(session: dict) -> tuple[DelayTable | None, list[dict]]:
    """τ_d(f) from each sinusoid of the frequency sweep (Table 6.1's delay): the phase lag of the
    tip angle behind the stage position, first cycle left out (transient), as a delay (s). The
    rows (all frequencies, JSON-ready: delay, gain in rad of tip angle per m of handle, ``valid``
    and the ``reason`` when not) are returned beside the table of the valid ones; None without a
    record or without a valid row."""
    rec = session.get("response_record")
    if rec is None:
        return None, []
    t, d = np.asarray(rec["t"], dtype=float), np.asarray(rec["handle"], dtype=float)
    phi = np.asarray(rec["tip"], dtype=float)[:, 2]
    rows = []
    for seg in rec["segments"]:
        f = float(seg["freq_hz"])
        sel = (t >= seg["t0"] + 1.0 / f) & (t <= seg["t1"])
        if np.count_nonzero(sel) < 10:
            continue
        ad, pd = _sine(t[sel], d[sel], f)
        ap, pp = _sine(t[sel], phi[sel], f)
        lag = (pd - pp) % (2 * math.pi)
        valid = ap >= DELAY_TIP_AMPLITUDE_MIN_RAD
        rows.append({"freq_hz": f, "delay_s": lag / (2 * math.pi * f), "gain_rad_per_m": ap / ad if ad > 0 else None,
                     "handle_amplitude_mm": ad * 1e3, "tip_amplitude_deg": math.degrees(ap), "valid": bool(valid),
                     **({} if valid else {"reason": "the tip hardly moved (knob amplitude within the play)"})})
    rows.sort(key=lambda r: r["freq_hz"])
    good = [r for r in rows if r["valid"]]
    if not good:
        return None, rows
    return DelayTable(tuple(r["freq_hz"] for r in good), tuple(r["delay_s"] for r in good)), rows


WALL_FRICTION_MIN_FORCE_GF = 5.0
"""Rows below this force (gf) are left out of the friction fit: the lean of a small force is
mostly the sensor's noise."""


def fit_wall_friction(presses: list[Press]) -> float | None:
    """Coulomb coefficient μ of the tip on the wall: while the tip slides the force on it leans
    by atan μ from the normal, to one side or the other with the sliding direction; rows taken
    while it sticks lie inside that cone. μ is the tangent of the median lean of the rows above
    ``WALL_FRICTION_MIN_FORCE_GF``: most settled rows of a push-then-release press lie on the
    cone's edges. None without presses."""
    lean = []
    for press in presses:
        for m in press.rows:
            if np.hypot(*m.force) > WALL_FRICTION_MIN_FORCE_GF * GF:
                lean.append(abs(math.remainder(math.atan2(m.force[1], m.force[0]) - press.normal, 2 * math.pi)))
    if not presses:
        return None
    if len(lean) < 4:
        raise ValueError("session.wall_presses: need at least 4 rows above "
                         f"{WALL_FRICTION_MIN_FORCE_GF:g} gf to fit the wall friction")
    return float(math.tan(float(np.median(lean))))


PRESS_MOVE_S = 0.1
"""Time the knob takes between two press rows (0.5 mm at the stage's speed), s: the fitter's
replay of the knob's staircase moves it right after a row is read and rests it until the next."""
FORCE_GAIN_MIN_ROWS = 4
"""Fewest press rows the force gain is fitted from (fewer: no gain, 1)."""
PLAY_AGREE_RAD = math.radians(0.05)
"""A press row is on the push branch whatever the play state the press began in when the
replays from either branch agree on its free angle within this."""


def press_free_angles(model: CatheterModel, rows: list[Measured], dt: float = 0.01) -> np.ndarray:
    """Free angle (rad) that the slave's own prediction gives at each row of one press, the rows
    in the order they were read (each with its time ``t``): the knob's staircase through the
    identified lag/creep response and the play between the map's branches, as the estimator
    follows it on line (the rows are settled: the tip's own lag is spent). A press begins in an
    unknown play state, so the replay runs twice, from either branch at the first row; rows
    where the two differ by more than ``PLAY_AGREE_RAD`` are NaN. A row read a few seconds
    after a knob step is not settled in the creep, so the map's angle at the row's handle would
    be off by up to a degree."""
    t = np.array([m.t for m in rows], dtype=float)
    h = np.array([m.handle for m in rows], dtype=float)
    knots_t, knots_h = [t[0]], [h[0]]
    for i in range(1, len(rows)):
        knots_t += [t[i - 1] + min(PRESS_MOVE_S, 0.5 * (t[i] - t[i - 1])), t[i]]
        knots_h += [h[i], h[i]]
    grid = np.arange(t[0], t[-1] + dt, dt)
    eff = model.response.simulate(grid, np.interp(grid, knots_t, knots_h))
    runs = [np.interp(t, grid, play_angles(model.hmap, eff, model.free_angle(float(h[0]), branch)))
            for branch in (1, -1)]
    return np.where(np.abs(runs[0] - runs[1]) <= PLAY_AGREE_RAD, runs[0], np.nan)


def fit_force_gain(model: CatheterModel, presses: list[Press]) -> tuple[float, dict]:
    """Factor g on the PRB's sensorless force (``CatheterModel.prb_force``) that best matches the
    force sensor over the sliding presses: least squares of |F| against g·F_PRB on the push rows
    above ``WALL_FRICTION_MIN_FORCE_GF``, F_PRB from each row's tip angle, the free angle of
    ``press_free_angles`` and the measured force's direction. The PRB 3R stands in for a
    continuous catheter, and on some catheters it reads a few percent high or low on every wall
    alike. Returns (g, report); g = 1 from fewer than ``FORCE_GAIN_MIN_ROWS`` rows or rows
    without times (the report says why)."""
    measured, prb = [], []
    for press in presses:
        if len(press.rows) < 2 or not all(math.isfinite(m.t) for m in press.rows):
            continue
        for m, phi_free in zip(press.rows, press_free_angles(model, press.rows)):
            f = float(np.hypot(*m.force))
            if m.direction != "push" or f <= WALL_FRICTION_MIN_FORCE_GF * GF or not math.isfinite(phi_free):
                continue
            e = model.prb_force(float(m.tip[2]), float(phi_free), math.atan2(m.force[1], m.force[0]), m.handle)
            if math.isfinite(e) and e > 0:
                measured.append(f)
                prb.append(e)
    if len(measured) < FORCE_GAIN_MIN_ROWS:
        return 1.0, {"gain": 1.0, "rows": len(measured),
                     "why": f"fewer than {FORCE_GAIN_MIN_ROWS} timed push rows above {WALL_FRICTION_MIN_FORCE_GF:g} gf"}
    f, e = np.array(measured), np.array(prb)
    g = float(f @ e / (e @ e))
    lo, hi = FORCE_GAIN_RANGE
    if not lo <= g <= hi:
        raise ValueError(f"session.wall_presses: the PRB reads {1 / g:.2f}x the force sensor on the presses "
                         f"(gain {g:.3f} outside [{lo:g}, {hi:g}]): it is no model of this catheter")
    ratio = f / (g * e)
    return g, {"gain": g, "rows": len(f), "ratio_rms": float(np.sqrt(np.mean((ratio - 1.0) ** 2)))}


def fit_free_tip(free: list[Measured]) -> FreeTipTable | None:
    """The free tip (x, y as the camera sees it) against its angle on the push branch of the
    sweep, rows closer than ``REST_MERGE_RAD`` in angle averaged; None with fewer than 2."""
    rows = sorted((m for m in free if m.direction == "push" and m.force is None), key=lambda m: m.tip[2])
    groups: list[list[np.ndarray]] = []
    for m in rows:
        if groups and m.tip[2] - np.mean([g[2] for g in groups[-1]]) < REST_MERGE_RAD:
            groups[-1].append(m.tip)
        else:
            groups.append([m.tip])
    if len(groups) < 2:
        return None
    mean = np.array([np.mean(g, axis=0) for g in groups])
    return FreeTipTable(tuple(mean[:, 2]), tuple(mean[:, 0]), tuple(mean[:, 1]))


@dataclass(frozen=True)
class EIFit:
    ei: float
    """N·m²."""
    r2: float
    n_points: int
    n_samples: int


def fit_ei(loaded: list[Measured], window_mm=EI_WINDOW_MM) -> EIFit:
    """EI from the moment balance EI·Δκ(s) = ((P − r(s)) × F)_z over the mid-section (eq 2.4)."""
    m_all, dk_all, used = [], [], 0
    for m in loaded:
        if m.shape is None or m.free_shape is None or m.force is None:
            continue
        s = m.shape.s_mm
        sel = (s >= window_mm[0]) & (s <= window_mm[1]) & (s <= m.free_shape.s_mm[-1])
        if np.count_nonzero(sel) < 5:
            continue
        # the same material point: under load the body slides in the sheath by the change of
        # the visible length, so the free curve is read that much further along
        shift = m.shape.length_mm - m.free_shape.length_mm
        dk = (m.shape.curvature_per_mm[sel] - m.free_shape.curvature_at(s[sel] - shift)) * 1e3   # 1/m
        r = np.stack([m.shape.x_mm[sel], m.shape.y_mm[sel]], axis=1) * 1e-3                        # m
        arm = m.tip[:2][None, :] - r
        moment = arm[:, 0] * m.force[1] - arm[:, 1] * m.force[0]                                  # N·m
        m_all.append(moment)
        dk_all.append(dk)
        used += 1
    if used == 0:
        raise ValueError("session.loaded: no sample with frames to fit EI from")
    M, dk = np.concatenate(m_all), np.concatenate(dk_all)
    if float(dk @ dk) <= 0:
        raise ValueError("session.loaded: the loads did not change the curvature; EI cannot be fitted")
    ei = float(M @ dk / (dk @ dk))
    if not ei > 0:
        raise ValueError(f"fitted EI is not positive ({ei:.3g} N·m²): check the force sign in the session")
    res = M - ei * dk
    r2 = 1.0 - float(res @ res) / float(((M - M.mean()) ** 2).sum())
    return EIFit(ei, r2, len(M), used)


def free_poses(samples: list[Measured]) -> np.ndarray:
    """The free-space tip pose of each sample's handle state, from the catheter's slipped base
    (N×3; m, m, rad): a sweep sample's own pose, a loaded sample's own free frame (the same
    knob position *and* play/hysteresis state, which a fresh approach need not share with the
    sweep's branches); NaN rows where the session has no free frame."""
    out = np.full((len(samples), 3), np.nan)
    for i, m in enumerate(samples):
        if m.force is None:
            out[i] = (m.tip[0] - m.slip, m.tip[1], m.tip[2])
        elif m.free_tip is not None:
            out[i] = (m.free_tip[0] - m.free_slip, m.free_tip[1], m.free_tip[2])
    return out


def tip_poses(samples: list[Measured]) -> np.ndarray:
    """Each sample's tip pose from the catheter's slipped base (N×3; m, m, rad)."""
    return np.array([[m.tip[0] - m.slip, m.tip[1], m.tip[2]] for m in samples])


def measured_rest(model: prb3r.PRB3R, samples: list[Measured], hmap: HysteresisMap | None = None) -> np.ndarray:
    """PRB rest angles (N×3, rad) of each sample's *measured* free pose (``free_poses``): the
    3R chain placed on it by inverse kinematics. A loaded sample without a free frame (a bench
    log) falls back to the tip-moment distribution of the handle map's angle."""
    poses = free_poses(samples)
    missing = ~np.isfinite(poses).all(axis=1)
    rest = np.zeros((len(samples), 3))
    if (~missing).any():
        rest[~missing], _ = prb3r.inverse_kinematics(model.gamma, model.length, poses[~missing], model.rigid_tip)
    if missing.any():
        if hmap is None:
            raise ValueError("session.loaded: a sample without a free-space frame needs the handle map")
        phi = np.array([float(hmap.angle(m.handle, m.direction)) for m, miss in zip(samples, missing) if miss])
        rest[missing] = model.moment_rest_angles(phi)
    return rest


def online_rest(cal: Calibration, samples: list[Measured]) -> np.ndarray:
    """PRB rest angles (N×3, rad) as the slave gets them on line: the handle map's free angle
    of each sample's knob position and direction, through the file's free configuration."""
    return np.array([cal.rest_angles(float(cal.handle_map.angle(m.handle, m.direction)), m.direction)
                     for m in samples])


def _loads(samples: list[Measured]) -> np.ndarray:
    return np.array([np.zeros(2) if m.force is None else m.force for m in samples])


POLISH_GAMMA_MIN = 0.03
"""Least link factor the continuous polish allows (a vanishing link turns the 3R chain into a
2R one, whose stiffness then runs away)."""
POLISH_K_RANGE = (0.1, 1.0e3)
"""Bounds of the normalised joint stiffnesses k_θ in the polish (a joint stiffer than 1000·EI/L
is rigid: the bound keeps the figure readable and the statics well conditioned)."""
POLISH_SCALE = (1e-3, 1e-3, math.radians(1.0))
"""Residual scales of the polish: 1 mm of tip position weighs as 1° of tip angle."""
POLISH_STARTS = ((0.15, 0.25, 0.25, 0.35), (0.25, 0.25, 0.25, 0.25), (0.1, 0.35, 0.35, 0.2))
"""Further starting link sets of the polish besides the §3.4 search's pick (the misfit has
local minima): the thesis' sheath model (Table 3.3), equal links, a centred set."""


def _polish(model: prb3r.PRB3R, free: list[Measured], loaded: list[Measured], hmap: HysteresisMap,
            starts=POLISH_STARTS) -> prb3r.PRB3R:
    """Continuous least-squares fit of γ0..γ3 and k_θ1..k_θ3 with the actuation as rest
    angles: every loaded sample's chain bends about the inverse kinematics of its own free
    frame, and its predicted tip pose under the measured force is compared with the frame's.
    The free poses enter through how far the chain falls short of reaching them."""
    from scipy.optimize import least_squares
    L, ei, tip = model.length, model.ei, model.rigid_tip
    f = _loads(loaded)
    pose = tip_poses(loaded)
    free_pose = np.concatenate([free_poses(free), free_poses(loaded)])
    free_pose = free_pose[np.isfinite(free_pose).all(axis=1)]
    scale = np.array(POLISH_SCALE)
    span = 1.0 - 4 * POLISH_GAMMA_MIN

    def unpack(p):
        e = np.exp(p[:4] - p[:4].max())
        return POLISH_GAMMA_MIN + span * e / e.sum(), np.exp(p[4:])

    def residuals(p):
        gamma, k = unpack(p)
        cand = prb3r.PRB3R(L, ei, gamma, k, rigid_tip=tip)
        _, reach = prb3r.inverse_kinematics(gamma, L, free_pose, tip)
        try:
            pred = cand.forward(f[:, 0], f[:, 1], rest=measured_rest(cand, loaded, hmap))
        except (ValueError, FloatingPointError):
            return np.full(pose.size + len(free_pose), 1e3)
        r = np.concatenate([((pred - pose) / scale).ravel(), reach / scale[0]])
        return np.where(np.isfinite(r), r, 1e3)

    k_lo, k_hi = np.log(POLISH_K_RANGE)
    bounds = ([-30.0] * 4 + [k_lo] * 3, [30.0] * 4 + [k_hi] * 3)

    def packed(gamma, k_theta):
        g0 = np.clip((np.asarray(gamma) - POLISH_GAMMA_MIN) / span, 1e-3, None)
        p = np.concatenate([np.log(g0 / g0.sum()), np.clip(np.log(k_theta), k_lo + 1e-6, k_hi - 1e-6)])
        return np.clip(p, -29.0, 29.0)

    best, best_cost = None, np.inf
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        for gamma0 in (model.gamma, *starts):
            sol = least_squares(residuals, packed(gamma0, model.k_theta), bounds=bounds, diff_step=1e-3,
                                max_nfev=200)
            if np.isfinite(sol.cost) and sol.cost < best_cost:
                best, best_cost = sol, sol.cost
    gamma, k = unpack(best.x)
    return prb3r.PRB3R(L, ei, tuple(gamma / gamma.sum()), tuple(k), rigid_tip=tip)


REST_MERGE_RAD = math.radians(0.5)
"""Sweep samples whose free tip angles lie closer than this are averaged into one row of the
free-configuration table (the knob's dead zone leaves several near 0°)."""


def fit_rest_table(model: prb3r.PRB3R, free: list[Measured], direction: str) -> RestTable | None:
    """Free configuration of one knob branch: the rest angles (inverse kinematics) of its sweep
    samples against their tip angles, or None with fewer than two distinct angles."""
    rows = [m for m in free if m.direction == direction and m.force is None]
    if not rows:
        return None
    rest = measured_rest(model, rows)
    order = np.argsort(rest.sum(axis=1))
    rest = rest[order]
    groups: list[list[np.ndarray]] = [[rest[0]]]
    for r in rest[1:]:
        if r.sum() - np.mean(groups[-1], axis=0).sum() < REST_MERGE_RAD:
            groups[-1].append(r)
        else:
            groups.append([r])
    if len(groups) < 2:
        return None
    theta = np.array([np.mean(g, axis=0) for g in groups])
    return RestTable(tuple(theta.sum(axis=1)), tuple(map(tuple, theta)))


def fit_prb(free: list[Measured], loaded: list[Measured], hmap: HysteresisMap, geometry: Geometry, ei: float,
            progress: Progress | None = None,
            objective: str = "pose") -> tuple[prb3r.PRB3R, dict[str, RestTable] | None]:
    """PRB 3R parameters and the free configuration of each knob branch.

    1. The §3.4 search (``prb3r.optimize``) on rows (fx, fy, mz, x, y, φ) with the actuation as
       a tip moment (mz from each sample's measured free angle, made consistent with the
       fitted stiffnesses by repeating the search) — the starting point.
    2. ``_polish`` (``objective="pose"``): γ and k_θ on the loaded tip poses with the
       actuation as rest angles. With ``objective="force"`` the search picks the model of
       least sensorless force error instead (``prb3r.optimize``) and is kept as it is.
    3. ``fit_rest_table`` for the push and pull branches of the sweep."""
    samples = [m for m in free if m.direction == "push"] + loaded
    phi_free = free_poses(samples)[:, 2]
    known = np.isfinite(phi_free)
    phi_free[~known] = [float(hmap.angle(m.handle, m.direction)) for m, k in zip(samples, known) if not k]
    model = prb3r.PRB3R(geometry.flex_length, ei, rigid_tip=geometry.tip_length)
    steps = PRB_ITERATIONS + 1
    f = _loads(samples)
    for it in range(PRB_ITERATIONS):
        rows = np.column_stack([f, model.actuation_moment(phi_free), tip_poses(samples)])
        try:
            with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)          # a runaway polish is handled below
                model = prb3r.optimize(rows, geometry.flex_length, ei, rigid_tip=geometry.tip_length,
                                       objective=objective)
        except (ValueError, FloatingPointError):
            # the stage-2 polish can run away where no 3R chain fits; keep the §3.4 pick then
            model = prb3r.optimize(rows, geometry.flex_length, ei, rigid_tip=geometry.tip_length, refine=False)
        if progress:
            progress(it + 1, steps, "PRB search")
    report = model.report
    if loaded and objective == "pose":
        model = _polish(model, free, loaded, hmap)
    model.report = report
    tables = {d: t for d in ("push", "pull") if (t := fit_rest_table(model, free, d)) is not None}
    if progress:
        progress(steps, steps, "PRB search")
    return model, tables or None


def prb_pose_errors(model: prb3r.PRB3R, samples: list[Measured], rest: np.ndarray,
                    truth_tips: np.ndarray | None = None) -> dict:
    """Tip pose error of the PRB model bent about ``rest`` (N×3, rad; ``measured_rest`` or
    ``online_rest``) under each sample's measured force, its base moved by the slip the frame
    shows, against the measured tip poses or ``truth_tips`` (N×3, sheath frame, in the order
    of ``samples``) when given."""
    ref = np.array([m.tip for m in samples]) if truth_tips is None else np.asarray(truth_tips, dtype=float)
    f = _loads(samples)
    pred = np.asarray(model.forward(f[:, 0], f[:, 1], rest=rest), dtype=float).reshape(-1, 3)
    pred[:, 0] += np.array([m.slip for m in samples])
    d = np.hypot(pred[:, 0] - ref[:, 0], pred[:, 1] - ref[:, 1])
    return {"tip_rmse_mm": float(np.sqrt(np.mean(d ** 2)) * 1e3), "tip_max_mm": float(d.max() * 1e3),
            "angle_rmse_deg": float(np.degrees(np.sqrt(np.mean((pred[:, 2] - ref[:, 2]) ** 2)))), "n": len(samples)}


def fit_curvature_reference(free: list[Measured], loaded: list[Measured]) -> CurvatureReference:
    """Window-mean free curvature (1/m) against handle (m): the free frames of the loaded
    samples and the push branch of the sweep, averaged per handle."""
    pairs = [(m.handle, m.free_window_kappa) for m in loaded if m.free_window_kappa is not None]
    pairs += [(m.handle, m.window_kappa) for m in free if m.direction == "push" and m.window_kappa is not None]
    if len(pairs) < 2:
        raise ValueError("session: need free-space curvature at two or more handle displacements")
    h = np.round(np.array([p[0] for p in pairs]), 6)           # the same stage position read back
    k = np.array([p[1] for p in pairs])
    hs = np.unique(h)
    ks = np.array([k[h == v].mean() for v in hs])
    if len(hs) < 2:
        raise ValueError("session: free-space curvature known at one handle displacement only")
    return CurvatureReference(tuple(hs.tolist()), tuple(ks.tolist()))


def fit_force_index(loaded: list[Measured], ref: CurvatureReference) -> tuple[ForceRangeClassifier, dict]:
    """Gaussians of λ_F per force range, and their confusion matrix on the session's own samples."""
    rows = [m for m in loaded if m.window_kappa is not None]
    lam = force_index(np.array([m.window_kappa for m in rows]), ref.at(np.array([m.handle for m in rows])))
    ranges = force_range_of_newtons(np.array([np.hypot(*m.force) for m in rows]))
    clf = ForceRangeClassifier.fit(lam, ranges)
    P = confusion_matrix(ranges, clf.predict(lam))
    return clf, {"n_per_range": np.bincount(ranges, minlength=3).tolist(), "confusion_training": P.tolist()}


def fit_tip_compliance(loaded: list[Measured], geometry: Geometry) -> tuple[TipComplianceModel, dict]:
    """The tip-compliance force index (``slave.vision.tip_compliance``): compliances (slip,
    rotation in the sheath, 1/EI) from the loaded samples' pose changes against their own free
    frames, and the Gaussians of λ_C = |F̂| per force range; with its fit quality."""
    rows = [m for m in loaded if m.shape is not None and m.free_shape is not None and m.free_tip is not None
            and m.force is not None]
    if len(rows) < 6:
        raise ValueError(f"session.loaded: the tip compliance needs >= 6 samples with frames, got {len(rows)}")
    bases = [compliance_basis(ShapeView.mean_of([m.shape], [m.tip]), ShapeView.mean_of([m.free_shape], [m.free_tip]),
                              geometry.flex_length, geometry.tip_length) for m in rows]
    force = np.array([m.force for m in rows])
    magnitude = np.hypot(force[:, 0], force[:, 1])
    ranges = force_range_of_newtons(magnitude)
    c, clf, lam = fit_force_ranges(bases, force, ranges)
    P = confusion_matrix(ranges, clf.predict(lam))
    model = TipComplianceModel(c.slip, c.rotation, c.bending, clf.to_model())
    return model, {"ei_n_m2": c.ei, "base_rotation_stiffness_n_m_per_rad": 1.0 / c.rotation if c.rotation else None,
                   "slip_stiffness_n_per_m": 1.0 / c.slip if c.slip else None,
                   "force_rmse_gf": float(np.sqrt(np.mean((lam - magnitude) ** 2)) / GF),
                   "means": np.asarray(clf.means).tolist(), "stds": np.asarray(clf.stds).tolist(),
                   "labels": list(LABELS), "n_per_range": np.bincount(ranges, minlength=3).tolist(),
                   "confusion_training": P.tolist()}


# ------------------------------------------------------------------------- all together

def fit_session_strain(session: dict, free: list[Measured]) -> tuple[dict | None, dict | None]:
    """The optical strain sensor's maps (eqs 4.1, 4.2) from the free-space sweep's voltages
    (``strain_volts`` {fibre: V} per free sample) against the camera's tip angle and the handle:
    (the calibration file's ``strain`` section, its report), or (None, None) when the session
    recorded no voltages."""
    rows = session["free_space"]
    have = [i for i, r in enumerate(rows) if isinstance(r.get("strain_volts"), dict)]
    if not have:
        return None, None
    channels = tuple(k for k in FIBRE_NAMES if k in rows[have[0]]["strain_volts"])
    where = "session.free_space"
    volts = np.array([[_number(rows[i]["strain_volts"].get(c), f"{where}[{i}].strain_volts.{c}") for c in channels]
                      for i in have])
    fibres = fit_strain_sweep(volts, [free[i].tip[2] for i in have], [free[i].handle for i in have],
                              [free[i].direction == "push" for i in have], channels)
    report = {k: {"angle_rmse_deg": math.degrees(f.angle_of_voltage.report.rmse), "r2": f.angle_of_voltage.report.r2,
                  "slope_deg_per_v": math.degrees(f.angle_of_voltage.slope), "samples": len(have)}
              for k, f in fibres.items()}
    return fibres, report


def calibrate_session(path: str | Path, catheter_id: str | None = None, progress: Progress | None = None,
                      prb_objective: str = "pose") -> tuple[Calibration, dict]:
    """The calibration and its fit-quality report from the session at ``path``."""
    session = load_session(path)
    geo = session["geometry"]
    geometry = Geometry(float(geo["flex_length"]), float(geo["tip_length"]), float(geo["diameter"]))
    free, loaded = measure_session(session, progress=progress)
    hmap = fit_handle_map(free)
    presses = measure_presses(session, free, hmap, progress)
    response = fit_response(session, hmap)
    delay, delay_rows = fit_delay(session)
    mu = fit_wall_friction(presses)
    free_tip = fit_free_tip(free)
    # the sliding presses load the tip across its axis, as the scenarios' walls do; their
    # rows going up (push branch) join the PRB fit
    press_rows = [m for p in presses for m in p.rows if m.direction == "push" and np.hypot(*m.force) > 2 * GF]
    ei_fit = fit_ei(loaded)
    # EI from the tip compliance, which separates the bending from the body's rotation and
    # slip in the sheath; the curvature moment balance is reported beside it
    tcm, tc_report = fit_tip_compliance(loaded, geometry)
    ei = tc_report["ei_n_m2"]
    model, tables = fit_prb(free, loaded + press_rows, hmap, geometry, ei, progress, prb_objective)
    ref = fit_curvature_reference(free, loaded)
    clf, fi_report = fit_force_index(loaded, ref)
    strain, strain_report = fit_session_strain(session, free)
    cal = Calibration(
        catheter_id=catheter_id or str(session.get("catheter_id") or "cath0"),
        geometry=geometry, ei=ei,
        prb=PRBParams(tuple(model.gamma), tuple(model.k_theta), tables),
        handle_map=hmap, free_curvature_ref=ref, force_index=clf.to_model(), tip_compliance=tcm,
        response=response, delay=delay, wall_friction=mu, free_tip=free_tip, strain=strain,
        source=f"catheter-slave calibrate {Path(path).name}: {session.get('source', '')}".strip(),
    )
    drag, drag_report = fit_wire_drag(session, CatheterModel(cal))
    if drag is not None:
        cal = replace(cal, prb=replace(cal.prb, drag=drag))
    gain, gain_report = fit_force_gain(CatheterModel(cal), presses)
    cal = replace(cal, force_gain=gain)
    report = {
        "samples": {"free_space": len(free), "loaded": len(loaded)},
        "handle_map": {d: {"r2": b.report.r2, "rmse_deg": math.degrees(b.report.rmse), "n": b.report.n}
                       for d, b in (("push", hmap.push), ("pull", hmap.pull)) if b.report is not None},
        "ei": {"value_n_m2": ei, "from": "tip compliance",
               "moment_balance": {"value_n_m2": ei_fit.ei, "r2": ei_fit.r2, "points": ei_fit.n_points,
                                  "samples": ei_fit.n_samples}},
        "prb": {"gamma": list(model.gamma), "k_theta": list(model.k_theta),
                "criterion": model.report.criterion if model.report else None,
                "rest_rows": {d: len(t.phi_free) for d, t in (tables or {}).items()},
                **prb_pose_errors(cal.model, free + loaded, online_rest(cal, free + loaded)),
                "by_set": {name: prb_pose_errors(cal.model, rows, online_rest(cal, rows)) for name, rows in
                           (("push", [m for m in free if m.direction == "push"]),
                            ("pull", [m for m in free if m.direction == "pull"]), ("loaded", loaded)) if rows},
                **({"loaded_own_free_frame": prb_pose_errors(cal.model, loaded, measured_rest(cal.model, loaded, hmap))}
                   if loaded else {})},
        "force_index": {"means": np.asarray(clf.means).tolist(), "stds": np.asarray(clf.stds).tolist(),
                        "labels": list(LABELS), **fi_report},
        "tip_compliance": tc_report,
        "strain": strain_report,
        "response": None if response is None else response.to_dict(),
        "wire_drag": drag_report,
        "delay": delay_rows,
        "wall_friction": mu,
        "force_gain": gain_report,
        "presses": {"walls": len(presses), "rows": sum(len(p.rows) for p in presses), "prb_rows": len(press_rows),
                    **({"prb": prb_pose_errors(cal.model, press_rows, online_rest(cal, press_rows))} if press_rows else {})},
        "missing": list(cal.missing),
    }
    return cal, report


def format_report(report: dict) -> str:
    """The fit quality as a few readable lines."""
    hm = report["handle_map"]
    lines = [f"samples: {report['samples']['free_space']} free-space, {report['samples']['loaded']} loaded"]
    for d, r in hm.items():
        lines.append(f"handle map ({d}): R² {r['r2']:.4f}, RMSE {r['rmse_deg']:.2f}° over {r['n']} samples")
    e = report["ei"]
    b = e["moment_balance"]
    lines.append(f"EI: {e['value_n_m2']:.4g} N·m² (tip compliance; the curvature moment balance gives "
                 f"{b['value_n_m2']:.4g}, R² {b['r2']:.3f}, {b['samples']} samples)")
    p = report["prb"]
    lines.append(f"PRB 3R: γ {[round(g, 3) for g in p['gamma']]}, kθ {[round(k, 3) for k in p['k_theta']]}; "
                 f"free configuration {p['rest_rows'] or 'none (tip moment)'} rows")
    lines.append(f"  tip RMSE {p['tip_rmse_mm']:.2f} mm (max {p['tip_max_mm']:.2f}), angle RMSE {p['angle_rmse_deg']:.2f}° "
                 "(actuation as on line: handle map → free configuration)")
    if p.get("by_set"):
        lines.append("  tip RMSE by set: " + ", ".join(f"{k} {v['tip_rmse_mm']:.2f} mm (n={v['n']})"
                                                      for k, v in p["by_set"].items()))
    if "loaded_own_free_frame" in p:
        h = p["loaded_own_free_frame"]
        lines.append(f"  loaded samples bent about their own free frame: tip RMSE {h['tip_rmse_mm']:.2f} mm "
                     f"(max {h['tip_max_mm']:.2f}), angle RMSE {h['angle_rmse_deg']:.2f}°")
    f = report["force_index"]
    lines.append("force index λ: " + ", ".join(f"{lab} {m:.3f}±{s:.3f}" for lab, m, s in zip(f["labels"], f["means"], f["stds"]))
                 + f" (samples per range {f['n_per_range']})")
    P = np.array(f["confusion_training"])
    lines.append("  correct-range rate on the session (training) samples: "
                 + ", ".join(f"{lab} {P[i, i]:.2f}" for i, lab in enumerate(f["labels"])))
    t = report.get("tip_compliance")
    if t:
        lines.append(f"tip compliance: EI {t['ei_n_m2']:.4g} N·m², base rotation "
                     f"{t['base_rotation_stiffness_n_m_per_rad'] or float('inf'):.3g} N·m/rad, slip "
                     f"{t['slip_stiffness_n_per_m'] or float('inf'):.3g} N/m; |F| RMSE {t['force_rmse_gf']:.2f} gf")
        P = np.array(t["confusion_training"])
        lines.append("  force range from |F| (training): " + ", ".join(f"{lab} {P[i, i]:.2f}"
                                                                     for i, lab in enumerate(t["labels"])))
    r = report.get("response")
    if r:
        lines.append(f"response: lag {r['lag_s']:.3f} s, creep {r['creep_frac']:.2f} over {r['creep_s']:.2f} s, "
                     f"dead time {r['dead_time_s'] * 1e3:.0f} ms, tip lag {r.get('tip_lag_s', 0.0) * 1e3:.0f} ms "
                     f"(tip-angle RMSE {math.degrees(r['fit_rmse'] or 0):.2f}°)")
    wd = report.get("wire_drag")
    if wd and "tau_s" in wd:
        lines.append(f"wire drag: τ {wd['tau_s']:.2f} s on the PRB chain"
                     + (f" ({wd['why']})" if "why" in wd else f", {[round(v, 3) for v in wd['drag']]} s") +
                     f"; free tip RMSE {wd['tip_rmse_without_mm']:.2f} → {wd['tip_rmse_mm']:.2f} mm over "
                     f"{wd['frames']} frames (rates to {wd['max_rate_deg_s']:.0f}°/s)")
    if report.get("delay"):
        lines.append("delay τ_d(f): " + ", ".join(
            f"{d['freq_hz']:g} Hz " + (f"{d['delay_s'] * 1e3:.0f} ms" if d["valid"] else
                                       f"invalid (tip moved {d['tip_amplitude_deg']:.2f}°)") for d in report["delay"]))
    if report.get("wall_friction") is not None:
        pr = report["presses"]
        lines.append(f"wall friction μ {report['wall_friction']:.3f} ({pr['rows']} rows on {pr['walls']} walls; "
                     f"{pr['prb_rows']} of them in the PRB fit"
                     + (f", tip RMSE {pr['prb']['tip_rmse_mm']:.2f} mm" if "prb" in pr else "") + ")")
    fg = report.get("force_gain")
    if fg is not None:
        lines.append(f"force gain {fg['gain']:.3f} on the PRB's force ({fg['rows']} press rows"
                     + (f", RMS misfit {100 * fg['ratio_rms']:.1f} %)" if "ratio_rms" in fg else f": {fg['why']})"))
    if report.get("missing"):
        lines.append("not in the session, so not in the file: " + ", ".join(report["missing"]))
    return "\n".join(lines)


class ProgressBar:
    """A one-line progress bar on a stream (stderr): ``label [#####.....] i/n``."""

    def __init__(self, stream=None, width: int = 30) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self._label: str | None = None
        self._filled = -1

    def __call__(self, done: int, total: int, label: str) -> None:
        filled = int(self.width * done / max(total, 1))
        if label == self._label and filled == self._filled and done < total:
            return                                    # redraw only when the bar moves
        if label != self._label and self._label is not None:
            self.stream.write("\n")
        self._label, self._filled = label, filled
        self.stream.write(f"\r{label:<12} [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total}")
        self.stream.flush()

    def close(self) -> None:
        if self._label is not None:
            self.stream.write("\n")
            self.stream.flush()
