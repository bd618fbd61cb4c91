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

``calibrate_session(path)`` returns the ``shared.calibration.Calibration`` and a report of the
fit quality (JSON-ready).
"""
from __future__ import annotations

import json
import math
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from shared.calibration import Calibration, CurvatureReference, Geometry, PRBParams, RestTable, TipComplianceModel
from shared.models import prb3r
from shared.models.maps import HandleAngleMap, HysteresisMap
from shared.units import GF
from slave.vision.centerline import Centerline, extract_centerline_detailed
from slave.vision.force_index import (LABELS, WINDOW_MM, ForceRangeClassifier, confusion_matrix, force_index,
                                      force_range_of_newtons, window_mean_curvature)
from slave.vision.markers import track_markers_detailed
from slave.vision.tip_compliance import ShapeView, compliance_basis, fit_force_ranges

SESSION_FORMAT = "catheter-calibration-session"
SESSION_VERSION = 1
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
    if data.get("version") != SESSION_VERSION:
        raise ValueError(f"{p}: unsupported session version {data.get('version')!r} (this code reads {SESSION_VERSION})")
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


# ------------------------------------------------------------------------- the fits

def fit_handle_map(free: list[Measured]) -> HysteresisMap:
    """Eq 3.12 map per knob direction from the free-space tip angles."""
    branches = {}
    for direction in ("push", "pull"):
        rows = [m for m in free if m.direction == direction]
        if len(rows) >= 4:
            branches[direction] = HandleAngleMap.fit([m.handle for m in rows], [m.tip[2] for m in rows])
    if not branches:
        raise ValueError("session.free_space: need at least 4 samples of one direction for the handle map")
    if len(branches) == 1:
        return HysteresisMap.single(next(iter(branches.values())))
    return HysteresisMap(push=branches["push"], pull=branches["pull"])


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

def calibrate_session(path: str | Path, catheter_id: str | None = None, progress: Progress | None = None,
                      prb_objective: str = "pose") -> tuple[Calibration, dict]:
    """The calibration and its fit-quality report from the session at ``path``."""
    session = load_session(path)
    geo = session["geometry"]
    geometry = Geometry(float(geo["flex_length"]), float(geo["tip_length"]), float(geo["diameter"]))
    free, loaded = measure_session(session, progress=progress)
    hmap = fit_handle_map(free)
    ei_fit = fit_ei(loaded)
    # EI from the tip compliance, which separates the bending from the body's rotation and
    # slip in the sheath; the curvature moment balance is reported beside it
    tcm, tc_report = fit_tip_compliance(loaded, geometry)
    ei = tc_report["ei_n_m2"]
    model, tables = fit_prb(free, loaded, hmap, geometry, ei, progress, prb_objective)
    ref = fit_curvature_reference(free, loaded)
    clf, fi_report = fit_force_index(loaded, ref)
    cal = Calibration(
        catheter_id=catheter_id or str(session.get("catheter_id") or "cath0"),
        geometry=geometry, ei=ei,
        prb=PRBParams(tuple(model.gamma), tuple(model.k_theta), tables),
        handle_map=hmap, free_curvature_ref=ref, force_index=clf.to_model(), tip_compliance=tcm,
        source=f"catheter-slave calibrate {Path(path).name}: {session.get('source', '')}".strip(),
    )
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
