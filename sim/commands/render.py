"""``catheter-sim render``: one camera frame of the bench at a knob position, optionally pressing
on the tissue with a given contact force, with its ground truth.

The bench starts settled at the knob position (``World(handle0=...)``). Without ``--force-gf``
the tissue stays at its rest pose, or is moved back along its normal when the free tip would
touch it, so the frame shows the catheter in free space. With ``--force-gf F`` the wall is
brought up along its normal, gradually, until the settled contact force is F (Brent's method
on the wall's final offset; each evaluation is a fresh approach of ``APPROACH_S`` plus
``SETTLE_S`` of settling). The frame is rendered by
:func:`sim.render.render_frame` through ``World.render``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.optimize import brentq

from shared.cli import print_json
from shared.units import GF
from sim.commands._bench_args import add_bench_arguments, bench_from_args
from sim.config import BenchConfig
from sim.tissue import Fixed, Ramp
from sim.world import World

APPROACH_S = 0.5
"""Bench time (s) over which the wall is brought from just clear of the tip to its place: a
gradual approach keeps the rod on its physical equilibrium branch."""
SETTLE_S = 0.3
"""Bench time (s) allowed afterwards for the contact to settle (tissue damping time c/k ≈ 5 ms)."""
FREE_CLEARANCE = 0.005
"""Gap (m) kept between a free tip and a wall moved out of its way."""
MAX_PUSH = 0.04
"""Farthest the wall is moved past first touch when looking for a force, m."""
FORCE_TOL_GF = 0.05


def configure(parser: argparse.ArgumentParser) -> None:
    add_bench_arguments(parser)
    parser.add_argument("--handle-mm", type=float, required=True, help="knob displacement, mm (0-21)")
    parser.add_argument("--force-gf", type=float, default=None,
                        help="contact force on the tissue, gf (default: free space)")
    parser.add_argument("--out", required=True, metavar="PNG", help="where to write the frame (PNG)")
    parser.add_argument("--truth", metavar="JSON", help="where to write the frame's ground truth (JSON)")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    parser.add_argument("--clean", action="store_true", help="no sensor noise")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def settled_world(cfg: BenchConfig, handle: float, force: float | None, seed: int = 0) -> World:
    """A bench settled at knob position ``handle`` (m); with ``force`` (N) the tissue wall is
    moved along its normal until the settled contact force has that magnitude."""
    a = cfg.actuation
    if not (math.isfinite(handle) and a.stage_min <= handle <= a.stage_max):
        raise ValueError(f"--handle-mm must be within the stage travel {a.stage_min * 1e3:g}-{a.stage_max * 1e3:g} mm, "
                         f"got {handle * 1e3:g}")
    probe = World(cfg, seed=seed, handle0=handle, motion=Fixed(-1.0))   # wall far away: the free shape
    free_tip = np.array(probe.truth().tip[:2])
    # the wall at motion offset z has its surface at point + z·normal: the free tip touches at z = touch
    touch = float((free_tip - np.array(cfg.tissue.point)) @ np.array(cfg.tissue.normal))
    if force is None:
        offset = min(0.0, touch - FREE_CLEARANCE)
        world = World(cfg, seed=seed, handle0=handle, motion=Fixed(offset))
        world.advance(SETTLE_S)
        return world
    if not (math.isfinite(force) and force >= 0.0):
        raise ValueError(f"--force-gf must be >= 0, got {force / GF:g}")

    def pressed(offset: float) -> World:
        w = World(cfg, seed=seed, handle0=handle, motion=Ramp(touch - 0.001, offset, APPROACH_S))
        w.advance(APPROACH_S + SETTLE_S)
        return w

    def settled_force(offset: float) -> float:
        return pressed(offset).truth().force_magnitude

    offset = touch
    if force > 0.0:
        lo, hi = touch, touch + 0.002
        while settled_force(hi) < force:
            lo, hi = hi, touch + 2.0 * (hi - touch)
            if hi - touch > MAX_PUSH:
                raise ValueError(f"the tissue cannot be pressed to {force / GF:g} gf at {handle * 1e3:g} mm "
                                 f"(wall pushed {MAX_PUSH * 1e3:g} mm past first touch)")
        print(f"render: finding the wall offset for {force / GF:g} gf", file=sys.stderr)
        offset = brentq(lambda z: settled_force(z) - force, lo, hi, xtol=1e-7, rtol=1e-9, maxiter=60)
    world = pressed(offset)
    if abs(world.truth().force_magnitude - force) > FORCE_TOL_GF * GF:
        raise ValueError(f"could not settle at {force / GF:g} gf (got {world.truth().force_magnitude / GF:.2f} gf)")
    return world


def frame_record(world: World, truth_px: Any) -> dict[str, Any]:
    """Ground truth of a rendered bench frame: the frame's pixels plus the bench state."""
    t = world.truth()
    record = truth_px.to_dict()
    record.update({
        "handle_mm": t.handle * 1e3,
        "force_gf": t.force_magnitude / GF,
        "contact_force": list(t.contact_force),
        "in_contact": t.in_contact,
        "free_tip_angle_deg": math.degrees(t.free_tip_angle),
        "tissue_position": t.tissue_position,
        "tissue_offset_mm": float(world.motion.position(t.t)) * 1e3,
        "markers_m": {k: list(v) for k, v in t.markers.items()},
        "centerline_m": t.centerline.tolist(),
        "calibration": {"mm_per_px": world.cfg.camera.mm_per_px, "base_px": list(world.cfg.camera.base_px)},
    })
    return record


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"--out must name a .png file, got {args.out!r}")
    cfg = bench_from_args(args)
    force = None if args.force_gf is None else args.force_gf * GF
    world = settled_world(cfg, args.handle_mm * 1e-3, force, seed=args.seed)
    rng = None if args.clean else np.random.default_rng(args.seed)
    bgr, truth_px = world.render(rng=rng) if rng is not None else _clean_render(world)
    if not cv2.imwrite(str(out), bgr):
        raise ValueError(f"cannot write {args.out!r}")
    record = frame_record(world, truth_px)
    if args.truth:
        Path(args.truth).write_text(json.dumps(record, indent=1, allow_nan=False) + "\n")
    summary = {"out": str(out), "truth": args.truth, "handle_mm": record["handle_mm"],
               "force_gf": record["force_gf"], "in_contact": record["in_contact"],
               "tip_angle_deg": record["tip_angle_deg"], "markers_px": record["markers_px"],
               "base_px": record["base_px"], "markers_visible": record["markers_visible"]}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {out} (handle {summary['handle_mm']:.2f} mm, tip {summary['tip_angle_deg']:.1f} deg, "
              f"force {summary['force_gf']:.2f} gf)")
    return 0


def _clean_render(world: World) -> tuple[np.ndarray, Any]:
    """A noise-free frame of the world's current state."""
    from sim.render import render_frame

    t = world.truth()
    c, cam = world.cfg.catheter, world.cfg.camera
    point, normal = world.tissue_surface()
    return render_frame(cam.project(t.centerline), c.tip_length, c.diameter, world.seen_markers(),
                        (cam.project(point), cam.project_normal(normal)), cam, None, stamp=t.t)
