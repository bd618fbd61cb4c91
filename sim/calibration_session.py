"""A recorded calibration session of the simulated bench, in the format ``catheter-slave
calibrate`` reads.

The procedure follows the bench of thesis ch. 5-6 and is run on :class:`sim.world.World`:

1. *Free-space sweep*: the stage steps the knob 0 → max → 0 (``sweep_step_mm``), waits
   ``settle_s`` at every step, and the camera takes a frame (push and pull branches).
2. *Force-deflection samples*: for each sample a fresh bench is set at a handle displacement
   with the tissue wall retracted; the force sensor is biased and a free-space frame taken
   (the reference at exactly that handle state); then the wall moves in along its normal
   (tilted by ``wall_angle_deg`` from the tip axis) until it would reach ``penetration_mm``
   past the free tip; once settled the force sensor is averaged and a frame taken.

Session file (JSON, ``"format": "catheter-calibration-session"``, ``"version": 1``; SI units)::

    {"format": "catheter-calibration-session", "version": 1, "catheter_id": "cath0",
     "source": "...",
     "geometry": {"flex_length", "tip_length", "diameter", "marker_offsets": [proximal, distal]},
     "camera": {"mm_per_px", "base_px": [u, v]},
     "free_space": [{"handle", "direction": "push" | "pull", "frame": "frames/free_000.png"}, ...],
     "loaded": [{"handle", "direction", "frame", "free_frame", "force": [fx, fy]}, ...],
     "truth": {"free_space": [{"tip": [x, y, phi], "free_tip_angle"}, ...],
               "loaded": [{"tip", "force", "free_tip"}, ...]}}

``force`` is the force *on the catheter tip* in the base frame (N), i.e. minus the biased
sensor reading; ``handle`` the stage position read back (m); ``frame`` paths are relative to
the session file; ``marker_offsets`` are distances (m) of the marker centres from the proximal
end of the rigid tip. ``truth`` holds the simulator's ground truth for checks; the calibration
never reads it. A bench log may give ``"tip": [x, y, phi]`` and ``"curvature_window_mean"``
(1/m) per sample instead of frames.
"""
from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim.config import BenchConfig, load_bench_config, with_overrides
from sim.world import World

SESSION_FORMAT = "catheter-calibration-session"
SESSION_VERSION = 1


@dataclass(frozen=True)
class SessionPlan:
    """What the session records (lengths in mm, times in s, angles in degrees)."""

    sweep_step_mm: float = 1.5
    settle_s: float = 2.0
    sweep_speed_mm_s: float = 5.0
    loaded_handles_mm: tuple[float, ...] = (9.0, 12.0, 15.0, 18.0, 21.0)
    samples_per_handle: int = 12
    wall_angle_deg: tuple[float, float] = (-30.0, 30.0)
    """Range of the wall normal's tilt from the tip axis, drawn uniformly per sample."""
    penetration_mm: tuple[float, float] = (0.3, 10.0)
    """Range of the wall's advance past the free tip, drawn uniformly per sample."""
    approach_s: float = 0.25
    hold_s: float = 0.3
    force_average_s: float = 0.1
    step_s: float = 0.002
    """Bench integration step for the session: the recorded states are static, so a coarser
    step than the closed-loop default changes nothing but the run time."""


class _Approach:
    """Wall offset along its normal: ``start`` (m, < 0: retracted) until ``t0``, then a ramp to 0 by ``t1``."""

    def __init__(self, start: float, t0: float, t1: float) -> None:
        self.start, self.t0, self.t1 = float(start), float(t0), float(t1)

    def position(self, t):
        f = np.clip((np.asarray(t, dtype=float) - self.t0) / (self.t1 - self.t0), 0.0, 1.0)
        out = self.start * (1.0 - f)
        return float(out) if np.ndim(out) == 0 else out


def _save(img: np.ndarray, out_dir: Path, name: str) -> str:
    path = out_dir / "frames" / name
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")
    return f"frames/{name}"


def _settle(world: World, target: float, speed: float, settle_s: float) -> None:
    world.actuator.command(target, speed)
    t_end = world.t + abs(target - world.actuator.read().position) / speed + 0.5
    while world.t < t_end and (world.actuator.read().moving or abs(world.actuator.read().position - target) > 1e-7):
        world.advance(world.t + 0.05)
    world.advance(world.t + settle_s)


def free_space_sweep(cfg: BenchConfig, plan: SessionPlan, out_dir: Path, seed: int = 0,
                     progress: Callable[[str], None] | None = None) -> tuple[list[dict], list[dict]]:
    """Step 1: samples and truth of the free-space sweep, frames written to ``out_dir/frames``."""
    a = cfg.actuation
    world = World(cfg, seed=seed, handle0=a.stage_min)
    top = a.stage_max * 1e3
    up = np.arange(a.stage_min * 1e3, top + 1e-9, plan.sweep_step_mm)
    if up[-1] < top - 1e-9:
        up = np.append(up, top)
    targets = np.concatenate([up, up[-2::-1]]) * 1e-3
    directions = ["push"] * len(up) + ["pull"] * (len(up) - 1)
    samples, truth = [], []
    for i, (target, direction) in enumerate(zip(targets, directions)):
        _settle(world, float(target), plan.sweep_speed_mm_s * 1e-3, plan.settle_s)
        img, _ = world.render()
        tr = world.truth()
        samples.append({"handle": world.actuator.read().position, "direction": direction,
                        "frame": _save(img, out_dir, f"free_{i:03d}.png")})
        truth.append({"tip": list(tr.tip), "free_tip_angle": tr.free_tip_angle})
        if progress:
            progress(f"free-space sweep {i + 1}/{len(targets)}")
    return samples, truth


def loaded_sample(cfg: BenchConfig, handle: float, wall_angle: float, penetration: float, plan: SessionPlan,
                  seed: int) -> tuple[dict, dict, np.ndarray, np.ndarray]:
    """Step 2 for one sample: (sample without frame paths, truth, free frame, loaded frame)."""
    free = World(cfg, seed=seed, handle0=handle)
    tip0 = np.array(free.truth().tip)
    back = tip0[2] + math.pi + wall_angle                 # wall normal: against the tip, tilted
    n = np.array([math.cos(back), math.sin(back)])
    point = tip0[:2] + penetration * n                    # the surface `penetration` past the free tip
    wall = with_overrides(cfg, {"tissue.point": point.tolist(), "tissue.normal": n.tolist()})
    retract = -(penetration + 5e-3)
    t0 = 0.15
    world = World(wall, seed=seed, handle0=handle, motion=_Approach(retract, t0, t0 + plan.approach_s))
    world.advance(0.1)
    world.force_sensor.bias()                              # no contact yet: zero the sensor
    free_img, _ = world.render()
    free_tip = world.truth().tip
    world.advance(t0 + plan.approach_s + plan.hold_s)
    readings = []
    t_end = world.t + plan.force_average_s
    while world.t < t_end - 1e-9:
        world.advance(world.t + 0.005)
        r = world.force_sensor.read()
        readings.append((r.fx, r.fy))
    img, _ = world.render()
    tr = world.truth()
    force = -np.mean(readings, axis=0)                     # the sensor feels minus the force on the tip
    sample = {"handle": world.actuator.read().position, "direction": "push", "force": force.tolist()}
    truth = {"tip": list(tr.tip), "force": list(tr.contact_force), "free_tip": list(free_tip),
             "in_contact": tr.in_contact}
    return sample, truth, free_img, img


def generate_session(out_dir: str | Path, cfg: BenchConfig | None = None, plan: SessionPlan = SessionPlan(),
                     seed: int = 0, catheter_id: str = "cath0",
                     progress: Callable[[str], None] | None = None) -> Path:
    """Record a full session into ``out_dir`` (created); returns the session file's path."""
    cfg = load_bench_config() if cfg is None else cfg
    cfg = with_overrides(cfg, {"sim.step_s": plan.step_s, "sim.rod_period_s": 2 * plan.step_s})
    out = Path(out_dir)
    (out / "frames").mkdir(parents=True, exist_ok=True)
    free, free_truth = free_space_sweep(cfg, plan, out, seed, progress)
    rng = np.random.default_rng(seed)
    loaded, loaded_truth = [], []
    total = len(plan.loaded_handles_mm) * plan.samples_per_handle
    for h_mm in plan.loaded_handles_mm:
        for _ in range(plan.samples_per_handle):
            k = len(loaded)
            angle = math.radians(rng.uniform(*plan.wall_angle_deg))
            pen = 1e-3 * rng.uniform(*plan.penetration_mm)
            sample, truth, free_img, img = loaded_sample(cfg, h_mm * 1e-3, angle, pen, plan, seed + 1000 + k)
            sample["free_frame"] = _save(free_img, out, f"loaded_{k:03d}_free.png")
            sample["frame"] = _save(img, out, f"loaded_{k:03d}.png")
            loaded.append(sample)
            loaded_truth.append(truth)
            if progress:
                progress(f"force-deflection {k + 1}/{total}")
    c = cfg.catheter
    session = {
        "format": SESSION_FORMAT, "version": SESSION_VERSION, "catheter_id": catheter_id,
        "source": f"simulated bench (sim.calibration_session, seed {seed})",
        "geometry": {"flex_length": c.flex_length, "tip_length": c.tip_length, "diameter": c.diameter,
                     "marker_offsets": list(c.marker_offsets)},
        "camera": {"mm_per_px": cfg.camera.mm_per_px, "base_px": list(cfg.camera.base_px)},
        "free_space": free, "loaded": loaded,
        "truth": {"free_space": free_truth, "loaded": loaded_truth},
    }
    path = out / "session.json"
    path.write_text(json.dumps(session, indent=1, allow_nan=False) + "\n")
    return path


def render_handle_sweep_frames(n: int, cfg: BenchConfig | None = None,
                               seed: int = 0) -> tuple[list[np.ndarray], float, tuple[float, float]]:
    """``n`` camera frames of the free tip over the knob range (for benchmarks):
    (frames, mm_per_px, base_px)."""
    cfg = load_bench_config() if cfg is None else cfg
    a = cfg.actuation
    frames = []
    for d in np.linspace(a.stage_min, a.stage_max, n):
        img, _ = World(cfg, seed=seed, handle0=float(d)).render()
        frames.append(img)
    return frames, cfg.camera.mm_per_px, tuple(cfg.camera.base_px)


def _main(argv: Sequence[str] | None = None) -> int:
    import argparse
    ap = argparse.ArgumentParser(description="Record a simulated calibration session.")
    ap.add_argument("out_dir")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples-per-handle", type=int, default=SessionPlan.samples_per_handle)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="bench parameter override")
    args = ap.parse_args(argv)
    from sim.config import parse_overrides
    cfg = with_overrides(load_bench_config(), parse_overrides(args.set))
    plan = SessionPlan(samples_per_handle=args.samples_per_handle)
    path = generate_session(args.out_dir, cfg, plan, args.seed,
                            progress=lambda m: print(f"\r{m}   ", end="", file=sys.stderr, flush=True))
    print(file=sys.stderr)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(_main())
