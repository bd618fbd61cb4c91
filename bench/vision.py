"""Frames per second of the vision functions on 640×480 frames, on one core.

    python bench/vision.py --json [--frames N] [--source synthetic|sim]   # also on tissue frames
    python bench/vision.py --accuracy --json     # accuracy against the simulator's truth

Frames are rendered once (the simulator's renderer when available, else an OpenCV drawing of
a bent catheter), then each function runs over them repeatedly; the median of several timed
rounds is reported. OpenCV and the BLAS under numpy are held to one thread, and the primary
figures (``*_fps``) count the CPU time of that thread, so they are frames per second of one
core whatever else the shared machine runs; ``*_wall_fps`` beside them is the wall-clock
rate this run got (lower when other processes share the core).

``track_markers_tissue_fps`` runs ``track_markers`` on the same frames with a textured pink
tissue wall and a blue disc painted over their upper part (``sim.tissue_texture``), and
``tissue_frames_tracked`` / ``tissue_frames_wrong`` count the frames with a pose and those whose
markers moved off the clean frame's (a tissue blob taken for a marker).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import _bench  # first: import path (bench/sim.py must not shadow the sim package)

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")          # before numpy loads its BLAS: one thread

import cv2  # noqa: E402
import numpy as np

from slave.vision.centerline import extract_centerline, extract_centerline_detailed
from slave.vision.markers import track_markers


def _synthetic_frames(n: int) -> tuple[list[np.ndarray], float, tuple[float, float]]:
    """Bent catheters drawn with OpenCV: dark band, green base disc, two red tip discs."""
    mm_per_px, base = 0.15, (60.0, 400.0)
    rng = np.random.default_rng(0)
    frames = []
    for kappa in np.linspace(0.005, 0.04, n):
        s = np.arange(0.0, 80.0, 0.1)
        k = np.where(s < 65.0, kappa * np.minimum(np.clip(s / 20.0, 0, 1), np.clip((65.0 - s) / 15.0, 0, 1)), 0.0)
        phi = np.concatenate(([0.0], np.cumsum(k[:-1] * 0.1)))
        x, y = np.cumsum(np.cos(phi) * 0.1), np.cumsum(np.sin(phi) * 0.1)
        pts = np.stack([base[0] + x / mm_per_px, base[1] - y / mm_per_px], -1)
        img = np.full((480, 640, 3), 195, np.uint8)
        cv2.polylines(img, [np.round(pts * 16).astype(np.int32)], False, (38, 36, 34), 16, cv2.LINE_AA, 4)
        cv2.circle(img, (int(base[0]), int(base[1])), 12, (40, 185, 30), -1, cv2.LINE_AA)
        for sm in (68.0, 76.0):
            c = pts[int(sm / 0.1)]
            cv2.circle(img, (int(round(c[0] * 16)), int(round(c[1] * 16))), 160, (35, 30, 215), -1, cv2.LINE_AA, 4)
        noisy = img.astype(np.float32) + rng.normal(0, 3.0, img.shape).astype(np.float32)
        frames.append(np.clip(noisy, 0, 255).astype(np.uint8))
    return frames, mm_per_px, base


def _sim_frames(n: int) -> tuple[list[np.ndarray], float, tuple[float, float]]:
    from sim.calibration_session import render_handle_sweep_frames
    return render_handle_sweep_frames(n)


TISSUE_ROW = 150
"""The painted tissue wall covers the rows above this one (the tip stays below it)."""


def _tissue_frames(frames: list[np.ndarray]) -> list[np.ndarray]:
    """``frames`` with a pink tissue wall painted over their rows above ``TISSUE_ROW``."""
    from sim.tissue_texture import paint_tissue
    rng = np.random.default_rng(7)
    return [paint_tissue(f, (0.0, float(TISSUE_ROW)), (0.0, 1.0), rng) for f in frames]


def _tissue_check(clean, tissue, mm_per_px, base) -> dict:
    """Poses found on the tissue frames, and how many moved off the clean frame's by > 0.5 px
    (a tissue blob taken for a marker)."""
    found = wrong = 0
    for c, t in zip(clean, tissue):
        rc, rt = track_markers(c, mm_per_px, base), track_markers(t, mm_per_px, base)
        if rt is None:
            continue
        found += 1
        if rc is None or any(np.hypot(*(np.subtract(rt[k], rc[k]))) > 0.5 * mm_per_px
                             for k in ("proximal_mm", "distal_mm")):
            wrong += 1
    return {"tissue_frames_tracked": found, "tissue_frames_wrong": wrong}


def _accuracy(n_per_handle: int = 3, verbose: bool = False) -> dict:
    """Vision against the simulator's ground truth on bench frames (knob 6-21 mm; the default
    wall may touch the tip): marker centroids (px), marker angle (deg), centerline distance
    (px), mid-section curvature 22-50 mm from the base (pointwise relative RMS, and the relative
    error of its mean, where the mean |κ| exceeds 2e-3 /mm) against the rod's joint curvatures,
    and the arc length from the base point to the tip end (relative), per centerline method."""
    import math

    from sim.config import load_bench_config
    from sim.world import World
    from slave.vision.centerline import extract_centerline_detailed
    from slave.vision.markers import track_markers_detailed

    cfg = load_bench_config()
    cam = cfg.camera
    mmpp, base = cam.mm_per_px, tuple(cam.base_px)
    marker_err, angle_err = [], []
    per = {m: {"dist": [], "kappa": [], "kappa_mean": [], "length": []} for m in ("algorithm1", "trace")}
    for seed, d in enumerate(np.repeat(np.linspace(0.006, cfg.actuation.stage_max, 8), n_per_handle)):
        world = World(cfg, seed=seed, handle0=float(d))
        img, ft = world.render()
        tr = track_markers_detailed(img, mmpp, base)
        if not tr.ok:
            raise RuntimeError(f"markers lost at handle {d * 1e3:.1f} mm: {tr.reason}")
        for got, name in ((tr.proximal_px, "proximal"), (tr.distal_px, "distal")):
            marker_err.append(math.hypot(got[0] - ft.markers_px[name][0], got[1] - ft.markers_px[name][1]))
        angle_err.append(tr.angle_deg - math.degrees(ft.marker_angle))
        # truth: arc length from the point of the axis nearest the base point, curvature per segment
        c_m = world.truth().centerline
        if c_m[0, 0] > 0.0:          # body slid out of the sheath: it runs from the base point to the rod's base
            c_m = np.vstack([[0.0, 0.0], c_m])
        seg = np.diff(c_m, axis=0)
        arc = np.concatenate(([0.0], np.cumsum(np.hypot(*seg.T))))
        # arc length at the point of the axis nearest the base point (projection on the segments)
        t = np.clip(np.einsum("ij,ij->i", -c_m[:-1], seg) / np.einsum("ij,ij->i", seg, seg), 0.0, 1.0)
        foot = c_m[:-1] + t[:, None] * seg
        k = int(np.argmin(np.hypot(*foot.T)))
        s0 = arc[k] + t[k] * float(np.hypot(*seg[k]))
        truth_px = np.column_stack([cam.base_px[0] + c_m[:, 0] * 1e3 / mmpp, cam.base_px[1] - c_m[:, 1] * 1e3 / mmpp])
        theta = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        mid_arc = 0.5 * (arc[1:-1] + arc[:-2]) + 0.5 * np.diff(arc)[:-1]
        kappa_true = np.diff(theta) / (0.5 * (np.diff(arc)[1:] + np.diff(arc)[:-1]))       # 1/m at nodes
        s_true_mm = (mid_arc - s0) * 1e3
        length_true_mm = (arc[-1] - s0) * 1e3
        fine = np.linspace(0.0, arc[-1], 6000)
        tu = np.interp(fine, arc, truth_px[:, 0])
        tv = np.interp(fine, arc, truth_px[:, 1])
        for method in per:
            c = extract_centerline_detailed(img, mmpp, base, method=method)
            u, v = base[0] + c.x_mm / mmpp, base[1] - c.y_mm / mmpp
            per[method]["dist"].extend(float(np.min(np.hypot(tu - a, tv - b))) for a, b in zip(u, v))
            mid = (c.s_mm > 22.0) & (c.s_mm < 50.0)         # inside the rod's 20-60 mm plateau for any slip
            want = np.interp(c.s_mm[mid], s_true_mm, kappa_true) * 1e-3
            if np.mean(np.abs(want)) > 2e-3:                      # bent enough (tip > ~15°) for a relative figure
                per[method]["kappa"].append(float(np.sqrt(np.mean((c.curvature_per_mm[mid] - want) ** 2))
                                                  / np.mean(np.abs(want))))
                per[method]["kappa_mean"].append(float(abs(np.mean(c.curvature_per_mm[mid]) - np.mean(want))
                                                       / np.mean(np.abs(want))))
            per[method]["length"].append(abs(c.length_mm - length_true_mm) / length_true_mm)
            if verbose:
                print(method, round(d * 1e3, 2), "rms px", round(float(np.sqrt(np.mean(np.square(per[method]["dist"][-len(u):])))), 3),
                      "kappa", per[method]["kappa"][-1] if per[method]["kappa"] else None, "len", c.length_mm, length_true_mm,
                      file=sys.stderr)
    out = {"frames": len(angle_err), "marker_rms_px": float(np.sqrt(np.mean(np.square(marker_err)))),
           "angle_rms_deg": float(np.sqrt(np.mean(np.square(angle_err))))}
    for method, r in per.items():
        out[method] = {"centerline_rms_px": float(np.sqrt(np.mean(np.square(r["dist"])))),
                       "curvature_rel_rms_max": float(max(r["kappa"])),
                       "curvature_mean_rel_err_max": float(max(r["kappa_mean"])),
                       "arc_length_rel_err_max": float(max(r["length"]))}
    out["targets"] = {"marker_rms_px": 0.3, "angle_rms_deg": 0.5, "centerline_rms_px": 0.5,
                      "curvature_rel": 0.10, "arc_length_rel": 0.02}
    return out


def _fps(fn, frames, rounds: int) -> tuple[float, float]:
    """(fps by the CPU time of the calling thread, wall-clock fps): medians over ``rounds``."""
    cpu, wall = [], []
    for _ in range(rounds):
        c0, t0 = time.thread_time(), time.perf_counter()
        for f in frames:
            fn(f)
        cpu.append((time.thread_time() - c0) / len(frames))
        wall.append((time.perf_counter() - t0) / len(frames))
    return 1.0 / statistics.median(cpu), 1.0 / statistics.median(wall)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--source", choices=("auto", "synthetic", "sim"), default="auto")
    ap.add_argument("--accuracy", action="store_true",
                    help="print accuracy against the simulator's ground truth instead of speed")
    args = ap.parse_args(argv)
    if args.accuracy:
        acc = _accuracy()
        _bench.emit(acc, args.json)
        return 0
    cv2.setNumThreads(1)
    source = args.source
    frames = None
    if source in ("auto", "sim"):
        try:
            frames, mm_per_px, base = _sim_frames(args.frames)
            source = "sim"
        except ImportError:
            if source == "sim":
                raise
    if frames is None:
        frames, mm_per_px, base = _synthetic_frames(args.frames)
        source = "synthetic"
    out = {"source": source, "frames": len(frames), "shape": list(frames[0].shape), "threads": 1}
    for key, fn in (("track_markers", lambda f: track_markers(f, mm_per_px, base)),
                    ("extract_centerline", lambda f: extract_centerline(f, mm_per_px, base)),
                    ("extract_centerline_trace",
                     lambda f: extract_centerline_detailed(f, mm_per_px, base, method="trace"))):
        cpu, wall = _fps(fn, frames, args.rounds)
        out[f"{key}_fps"], out[f"{key}_wall_fps"] = round(cpu, 1), round(wall, 1)
    if source == "sim":
        tissue = _tissue_frames(frames)
        cpu, wall = _fps(lambda f: track_markers(f, mm_per_px, base), tissue, args.rounds)
        out["track_markers_tissue_fps"], out["track_markers_tissue_wall_fps"] = round(cpu, 1), round(wall, 1)
        out.update(_tissue_check(frames, tissue, mm_per_px, base))
    out["targets"] = {"track_markers_fps": 500, "track_markers_tissue_fps": 500, "extract_centerline_fps": 100}
    _bench.emit(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
