"""Frames per second of the vision functions on 640×480 frames, on one core.

    python bench/vision.py --json [--frames N] [--source synthetic|sim]

Frames are rendered once (the simulator's renderer when available, else an OpenCV drawing of
a bent catheter), then each function runs over them repeatedly; the median of several timed
rounds is reported. OpenCV is held to one thread so the figure is per core.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from slave.vision.centerline import extract_centerline, extract_centerline_detailed  # noqa: E402
from slave.vision.markers import track_markers  # noqa: E402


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


def _fps(fn, frames, rounds: int) -> float:
    per_round = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for f in frames:
            fn(f)
        per_round.append((time.perf_counter() - t0) / len(frames))
    return 1.0 / statistics.median(per_round)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--source", choices=("auto", "synthetic", "sim"), default="auto")
    args = ap.parse_args(argv)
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
    out = {
        "source": source, "frames": len(frames), "shape": list(frames[0].shape), "threads": 1,
        "track_markers_fps": _fps(lambda f: track_markers(f, mm_per_px, base), frames, args.rounds),
        "extract_centerline_fps": _fps(lambda f: extract_centerline(f, mm_per_px, base), frames, args.rounds),
        "extract_centerline_trace_fps": _fps(
            lambda f: extract_centerline_detailed(f, mm_per_px, base, method="trace"), frames, args.rounds),
        "targets": {"track_markers_fps": 500, "extract_centerline_fps": 100},
    }
    for k in ("track_markers_fps", "extract_centerline_fps", "extract_centerline_trace_fps"):
        out[k] = round(out[k], 1)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
