"""A recorded calibration session of the simulated bench, in the format ``catheter-slave
calibrate`` reads.

The procedure follows the bench of thesis ch. 5-6 and is run on :class:`sim.world.World`:

1. *Free-space sweep*: the stage steps the knob 0 → max → 0 (``sweep_step_mm``), waits
   ``settle_s`` at every step, and the camera takes a frame (push and pull branches).
2. *Force-deflection samples*: for each sample a fresh bench is set at a handle displacement
   with the tissue wall retracted; the force sensor is biased and a free-space frame taken
   (the reference at exactly that handle state); then the wall moves in along its normal
   (tilted by ``wall_angle_deg`` from the tip axis) until it would reach ``penetration_mm``
   past the free tip; once settled the force sensor is averaged and a frame taken. A press
   above ``max_force_gf``, or whose final state is not a rod equilibrium (the rod solve found
   none, :attr:`sim.world.Truth.converged`), is done again less deep.
3. *Frequency sweep* (``response_record``): in free space the knob holds, steps, then follows
   sinusoids at ``sweep_freqs_hz`` (0.1-2 Hz, the amplitude cut where the stage's speed or
   acceleration limit would clip it), then full-speed strokes near the top of its travel
   (``drive_sweeps``); the camera's tip tracker and the stage read-back are logged at every
   fresh frame. ``catheter-slave calibrate`` fits the lag/creep response to the
   whole record and reads τ_d(f) off each sinusoid.
4. *Sliding presses* (``wall_presses``): on each wall of ``sim.scenarios.walls.CALIBRATION_WALLS``
   the knob creeps up to contact, backs off past the play, then steps up through contact and
   back down, settling at every step (a frame and the averaged force sensor per step). Going
   up and coming down the tip slides both ways along the wall, so the force leans to both
   edges of the friction cone about the wall's normal (known from the set-up and recorded).
   The force sensor is biased once per wall with the tip free and read again with the tip
   backed off the wall before and after the press (``unloaded``), so the fitter can take out
   what its bias drifted by (a warming sensor) over the minutes a press takes.

Session file (docs/calibration.md; JSON, ``"format": "catheter-calibration-session"``, ``"version": 2``; SI units)::

    {"format": "catheter-calibration-session", "version": 2, "catheter_id": "cath0",
     "source": "...",
     "geometry": {"flex_length", "tip_length", "diameter", "marker_offsets": [proximal, distal]},
     "camera": {"mm_per_px", "base_px": [u, v]},
     "free_space": [{"handle", "direction": "push" | "pull", "frame": "frames/free_000.png"}, ...],
     "loaded": [{"handle", "direction", "frame", "free_frame", "force": [fx, fy]}, ...],
     "response_record": {"t": [...], "handle": [...], "tip": [[x, y, phi], ...],
                         "segments": [{"freq_hz", "t0", "t1"}, ...]},
     "wall_presses": [{"normal": [nx, ny], "rows": [{"handle", "direction", "force", "t", "frame"}, ...],
                       "unloaded": [{"t", "force": [fx, fy]}, ...]}, ...],
     "truth": {"free_space": [{"tip": [x, y, phi], "free_tip_angle"}, ...],
               "loaded": [{"tip", "force", "free_tip", "in_contact", "converged",
                           "rod_solves_failed"}, ...],
               "wall_presses": [[{"tip", "force", "converged"}, ...], ...],
               "rod_solves_failed", "redone_unconverged", "redone_force", "unconverged_kept",
               "press_rows_dropped"}}

``response_record``: the time of each camera frame (s, the tracker's stamp), the stage position
read back at it (m) and the tracker's tip pose (m, m, rad); ``segments`` mark each sinusoid
(its frequency, Hz, and span, s). ``wall_presses[i].rows[j].direction`` is the knob's motion
into that row (``push`` going up, ``pull`` coming down); ``t`` (s, the press's own clock) stamps
each row's force reading and each ``unloaded`` reading (the sensor with the tip off the wall,
the rows' sign). Both keys are optional: a press without them is fitted as its sensor read
it. Version 1 sessions have neither section; they calibrate, without a response, delay,
friction or free-tip model.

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

from shared.units import GF
from sim.config import BenchConfig, load_bench_config, with_overrides
from sim.world import World

SESSION_FORMAT = "catheter-calibration-session"
SESSION_VERSION = 2


@dataclass(frozen=True)
class SessionPlan:
    """What the session records (lengths in mm, times in s, angles in degrees)."""

    sweep_step_mm: float = 1.5
    settle_s: float = 12.0
    """Wait at every sweep step: the bench's creep (a fraction relaxing with a 2.2-s time
    constant) settles within ~5 time constants, so the sweep's states are the static ones the
    force-deflection samples start from."""
    sweep_speed_mm_s: float = 5.0
    loaded_handles_mm: tuple[float, ...] = (12.0, 15.0, 18.0, 21.0)
    """Where the free tip is bent enough for eq 5.10's ratio (≥ ~15°)."""
    samples_per_handle: int = 15
    wall_angle_deg: tuple[float, float] = (-25.0, 0.0)
    """Range of the wall normal's tilt from the tip axis, drawn uniformly per sample."""
    penetration_mm: tuple[float, float] = (0.3, 10.0)
    """Range of the wall's advance past the free tip, drawn uniformly per sample."""
    max_force_gf: float = 50.0
    """Calibration sessions press no harder than this: a sample whose sensor reads more is
    done again with the wall advanced ``backoff`` times as far (the slave itself backs off
    at 40 gf and faults at 60 gf, so harder presses lie outside what the model serves)."""
    backoff: float = 0.7
    approach_s: float = 0.25
    hold_s: float = 0.3
    force_average_s: float = 0.1
    step_s: float = 0.002
    """Bench integration step for the session: the recorded states are static, so a coarser
    step than the closed-loop default changes nothing but the run time."""
    sweep_freqs_hz: tuple[float, ...] = (0.1, 0.25, 0.4, 0.63, 1.0, 1.5, 2.0)
    """Frequencies of the free-space frequency sweep (Table 6.1's range, then up to 2 Hz); ()
    records no sweep (the session then gives no response or delay model)."""
    sweep_cycles: int = 4
    """Cycles recorded per sweep frequency (at least 8 s of record at the low ones)."""
    sweep_center_mm: float = 15.5
    sweep_amplitude_mm: float = 3.0
    """Largest sinusoid amplitude; cut at high frequency to 80 % of the stage's speed and
    acceleration limits."""
    drive_sweeps: tuple[tuple[float, float, float], ...] = ((0.5, 13.0, 21.0), (1.0, 14.5, 21.0), (1.5, 16.0, 21.0))
    """After the sinusoids, the knob driven at full speed between two positions (rate in Hz,
    low and high end in mm) for ``drive_sweep_s`` each: what force control on a beating wall
    asks of it (large, speed-limited strokes near the top of the travel, where small sinusoids
    never go)."""
    drive_sweep_s: float = 6.0
    press_walls: tuple | None = None
    """Walls of the sliding presses (``sim.scenarios.walls.Wall``); None: ``CALIBRATION_WALLS``,
    () records none."""
    press_settle_s: float = 3.0
    press_step_mm: float = 0.5
    press_depth_mm: float = 4.5
    """How far past first contact the sliding presses step the knob."""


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
    # free space: the bench's tissue wall is moved well out of the tip's reach
    world = World(with_overrides(cfg, FAR_WALL), seed=seed, handle0=a.stage_min)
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
                        "frame": _save(img, out_dir, f"free_{i:03d}.png"),
                        "strain_volts": _strain_volts(world)})
        truth.append({"tip": list(tr.tip), "free_tip_angle": tr.free_tip_angle})
        if progress:
            progress(f"free-space sweep {i + 1}/{len(targets)}")
    return samples, truth


STRAIN_AVERAGE = 20
"""Strain-sensor samples (1 ms apart) averaged per settled free-space step."""


def _strain_volts(world: World) -> dict[str, float]:
    """The strain sensor's fibre voltages (V) averaged over ``STRAIN_AVERAGE`` samples, settled."""
    rows = []
    for _ in range(STRAIN_AVERAGE):
        world.advance(world.t + 1e-3)
        rows.append(world.strain_sensor.read().volts)
    mean = np.mean(rows, axis=0)
    return {name: float(v) for name, v in zip(world.strain_sensor.channels, mean)}


FAR_WALL = {"tissue.point": [0.0, 1.0], "tissue.normal": [0.0, -1.0]}
"""The bench's tissue wall moved well out of the tip's reach (free space)."""


def loaded_sample(cfg: BenchConfig, handle: float, wall_angle: float, penetration: float, plan: SessionPlan,
                  seed: int, frames: int = 1) -> tuple[dict, dict, np.ndarray | list, np.ndarray | list]:
    """Step 2 for one sample: (sample without frame paths, truth, free frame, loaded frame);
    with ``frames`` > 1 the last two are lists of that many exposures of the same state."""
    free = World(with_overrides(cfg, FAR_WALL), seed=seed, handle0=handle)     # the bench's own wall out of reach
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
    free_imgs = [world.render()[0] for _ in range(frames)]
    free_tip = world.truth().tip
    world.advance(t0 + plan.approach_s + plan.hold_s)
    readings = []
    t_end = world.t + plan.force_average_s
    while world.t < t_end - 1e-9:
        world.advance(world.t + 0.005)
        r = world.force_sensor.read()
        readings.append((r.fx, r.fy))
    imgs = [world.render()[0] for _ in range(frames)]
    tr = world.truth()
    force = -np.mean(readings, axis=0)                     # the sensor feels minus the force on the tip
    sample = {"handle": world.actuator.read().position, "direction": "push", "force": force.tolist()}
    truth = {"tip": list(tr.tip), "force": list(tr.contact_force), "free_tip": list(free_tip),
             "in_contact": tr.in_contact, "converged": tr.converged,
             "rod_solves_failed": world.solve_stats["failed"]}
    if frames == 1:
        return sample, truth, free_imgs[0], imgs[0]
    return sample, truth, free_imgs, imgs


@dataclass
class PressCounts:
    """What it took to record a session's loaded samples."""

    rod_solves_failed: int = 0
    """Rod solves without an equilibrium, over every press tried (sim.world.World.solve_stats)."""
    redone_unconverged: int = 0
    """Presses done again less deep because the recorded state was not an equilibrium."""
    redone_force: int = 0
    """Presses done again less deep because they exceeded the force limit."""


def press(cfg: BenchConfig, handle: float, wall_angle: float, penetration: float, plan: SessionPlan, seed: int,
          counts: PressCounts, frames: int = 1, max_force_gf: float | None = None, tries: int = 8):
    """:func:`loaded_sample`, done again with the wall advanced ``plan.backoff`` times as far
    while the recorded state is not a converged rod equilibrium (the rod found none at that
    load: an almost straight tip loaded near its axis, stick-slip on the tissue) or, with
    ``max_force_gf``, the sensor reads more than that. ``counts`` is updated. A sample still
    unconverged after ``tries`` presses is returned as it is (its truth says so)."""
    for _ in range(tries):
        got = loaded_sample(cfg, handle, wall_angle, penetration, plan, seed, frames=frames)
        sample, truth = got[0], got[1]
        counts.rod_solves_failed += truth["rod_solves_failed"]
        if not truth["converged"]:
            counts.redone_unconverged += 1
        elif max_force_gf is not None and math.hypot(*sample["force"]) > max_force_gf * GF:
            counts.redone_force += 1
        else:
            break
        penetration *= plan.backoff
    return got


def _tracker_log(world: World, seconds: float, target, log: list) -> None:
    """Advance ``world`` by ``seconds`` commanding ``target`` (m, or a function of t) about four
    times per camera frame; append (stamp, handle read back at it, x, y, phi) per fresh frame."""
    step = world.cfg.sim.step_s
    sub = max(1, int(round(1.0 / (4 * world.cfg.camera.fps * step))))
    n = int(round(seconds / (sub * step)))
    hist_t, hist_d = [world.t], [world.actuator.read().position]
    last = log[-1][0] if log else None
    for _ in range(n):
        goal = target(world.t) if callable(target) else target
        world.actuator.command(float(goal), world.cfg.actuation.max_speed)
        world.advance(world.t + sub * step)
        hist_t.append(world.t)
        hist_d.append(world.actuator.read().position)
        obs = world.tracker.latest()
        if obs is None or obs.tip is None or (last is not None and obs.stamp <= last):
            continue
        last = obs.stamp
        log.append((obs.stamp, float(np.interp(obs.stamp, hist_t, hist_d)), *map(float, obs.tip)))


def response_record(cfg: BenchConfig, plan: SessionPlan, seed: int = 0,
                    progress: Callable[[str], None] | None = None) -> dict:
    """Step 3: the free-space frequency sweep as the tracker and the stage log it."""
    a = cfg.actuation
    c = plan.sweep_center_mm * 1e-3
    world = World(with_overrides(cfg, FAR_WALL), seed=seed + 500, handle0=c)
    log: list[tuple] = []
    _tracker_log(world, 3.0, c, log)
    for d in (c + 1.5e-3, c - 2.5e-3, c + 2.5e-3, c):
        _tracker_log(world, 3.0, d, log)
    segments = []
    for f in plan.sweep_freqs_hz:
        w = 2 * math.pi * f
        amp = min(plan.sweep_amplitude_mm * 1e-3, 0.8 * a.max_speed / w, 0.8 * a.max_accel / w ** 2)
        t0 = world.t
        _tracker_log(world, plan.sweep_cycles / f, lambda t, t0=t0, w=w, amp=amp: c + amp * math.sin(w * (t - t0)), log)
        segments.append({"freq_hz": f, "t0": t0, "t1": world.t})
        if progress:
            progress(f"frequency sweep {f:g} Hz")
    for f, lo, hi in plan.drive_sweeps:
        t0 = world.t
        _tracker_log(world, plan.drive_sweep_s, lambda t, t0=t0, f=f, lo=lo * 1e-3, hi=hi * 1e-3:
                     hi if math.sin(2 * math.pi * f * (t - t0)) >= 0 else lo, log)
        if progress:
            progress(f"full-speed strokes {lo:g}-{hi:g} mm at {f:g} Hz")
    arr = np.asarray(log, dtype=float)
    return {"t": arr[:, 0].tolist(), "handle": arr[:, 1].tolist(), "tip": arr[:, 2:5].tolist(),
            "segments": segments}


def _settled(world: World, target: float, seconds: float, average_s: float) -> tuple[float, np.ndarray]:
    """Move to ``target`` (m), settle ``seconds``, then average the biased sensor over
    ``average_s``: (handle read back, force on the tip (N), minus the sensor's reading)."""
    world.actuator.command(float(target), world.cfg.actuation.max_speed)
    world.advance(world.t + seconds)
    readings = []
    t_end = world.t + average_s
    while world.t < t_end - 1e-9:
        world.advance(world.t + 0.005)
        r = world.force_sensor.read()
        readings.append((r.fx, r.fy))
    force = -np.mean(readings, axis=0) if readings else np.full(2, math.nan)
    return world.actuator.read().position, force


def _unloaded(world: World, clear: float, seconds: float, average_s: float) -> dict:
    """The force sensor read with the tip off the wall (knob at ``clear``, m, settled
    ``seconds``): its stamp (s, mid-average) and ``force`` (N, the press rows' sign). Between
    such readings the fitter takes out what the sensor's bias drifted by during a press."""
    _, force = _settled(world, clear, seconds, average_s)
    return {"t": world.t - average_s / 2, "force": force.tolist()}


def wall_presses(cfg: BenchConfig, plan: SessionPlan, out_dir: Path, seed: int = 0,
                 progress: Callable[[str], None] | None = None) -> tuple[list[dict], list[list[dict]]]:
    """Step 4: sliding presses on each calibration wall, frames into ``out_dir/frames``."""
    from sim.scenarios.walls import CALIBRATION_WALLS
    a = cfg.actuation
    walls = CALIBRATION_WALLS if plan.press_walls is None else plan.press_walls
    presses, truths = [], []
    for wi, wall in enumerate(walls):
        world = World(with_overrides(cfg, wall.overrides(cfg.tissue.point[0])), seed=seed + 700 + wi, handle0=0.010)
        world.advance(0.2)
        world.force_sensor.bias()                   # the tip is in free space: zero the sensor
        d = 0.010
        unloaded = [_unloaded(world, d, 0.0, plan.force_average_s)]
        while d < a.stage_max:                      # creep up to first contact
            _, f = _settled(world, d, 0.2, 0.02)
            if math.hypot(*f) > 3 * GF:
                break
            d += 0.2e-3
        d_contact = d - 0.5e-3
        clear = max(d_contact - 5e-3, a.stage_min)    # back past the play: the tip off the wall
        unloaded.append(_unloaded(world, clear, plan.press_settle_s, plan.force_average_s))
        up = np.arange(d_contact - 2e-3, min(d_contact + plan.press_depth_mm * 1e-3, a.stage_max) + 1e-9,
                       plan.press_step_mm * 1e-3)
        rows, truth = [], []

        def take(target: float, direction: str) -> float:
            handle, force = _settled(world, target, plan.press_settle_s, plan.force_average_s)
            stamp = world.t - plan.force_average_s / 2
            img, _ = world.render()
            tr = world.truth()
            truth.append({"tip": list(tr.tip), "force": list(tr.contact_force), "converged": tr.converged})
            if tr.converged:                        # a state that is no rod equilibrium is left out
                rows.append({"handle": handle, "direction": direction, "force": force.tolist(), "t": stamp,
                             "frame": _save(img, out_dir, f"press_{wi}_{len(truth) - 1:03d}.png")})
            return float(math.hypot(*force))

        top = up[0]
        for target in up:
            top = float(target)
            if take(top, "push") > plan.max_force_gf * GF:
                break
        for target in np.arange(top - plan.press_step_mm * 1e-3, d_contact - 3e-3, -plan.press_step_mm * 1e-3):
            if take(float(target), "pull") < 1 * GF:
                break
        unloaded.append(_unloaded(world, clear, plan.press_settle_s, plan.force_average_s))
        n = wall.normal()
        presses.append({"normal": [float(n[0]), float(n[1])], "rows": rows, "unloaded": unloaded})
        truths.append(truth)
        if progress:
            progress(f"sliding presses, wall {wi + 1}/{len(walls)}")
    return presses, truths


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
    counts = PressCounts()
    total = len(plan.loaded_handles_mm) * plan.samples_per_handle
    for h_mm in plan.loaded_handles_mm:
        for _ in range(plan.samples_per_handle):
            k = len(loaded)
            angle = math.radians(rng.uniform(*plan.wall_angle_deg))
            pen = 1e-3 * rng.uniform(*plan.penetration_mm)
            sample, truth, free_img, img = press(cfg, h_mm * 1e-3, angle, pen, plan, seed + 1000 + k, counts,
                                                 max_force_gf=plan.max_force_gf)
            sample["free_frame"] = _save(free_img, out, f"loaded_{k:03d}_free.png")
            sample["frame"] = _save(img, out, f"loaded_{k:03d}.png")
            loaded.append(sample)
            loaded_truth.append(truth)
            if progress:
                progress(f"force-deflection {k + 1}/{total}")
    record = response_record(cfg, plan, seed, progress) if plan.sweep_freqs_hz else None
    presses, press_truth = wall_presses(cfg, plan, out, seed, progress)
    c = cfg.catheter
    session = {
        "format": SESSION_FORMAT, "version": SESSION_VERSION, "catheter_id": catheter_id,
        "source": f"simulated bench (sim.calibration_session, seed {seed})",
        "geometry": {"flex_length": c.flex_length, "tip_length": c.tip_length, "diameter": c.diameter,
                     "marker_offsets": list(c.marker_offsets)},
        "camera": {"mm_per_px": cfg.camera.mm_per_px, "base_px": list(cfg.camera.base_px)},
        "free_space": free, "loaded": loaded, **({"response_record": record} if record else {}),
        "wall_presses": presses,
        "truth": {"free_space": free_truth, "loaded": loaded_truth, "wall_presses": press_truth,
                  "rod_solves_failed": counts.rod_solves_failed, "redone_unconverged": counts.redone_unconverged,
                  "redone_force": counts.redone_force,
                  "unconverged_kept": sum(not t["converged"] for t in loaded_truth),
                  "press_rows_dropped": sum(not t["converged"] for p in press_truth for t in p)},
    }
    path = out / "session.json"
    path.write_text(json.dumps(session, indent=1, allow_nan=False) + "\n")
    return path


SECOND_CATHETER = {"catheter.ei": 1.4e-3, "catheter.ramp_length": 0.012, "catheter.plateau_end": 0.052}
"""A differently built catheter for the force-index study: softer (EI 1.4e-3 N·m² against the
default 2e-3), its curvature ramp shorter and its constant-curvature section ending 8 mm earlier."""
EXPERIMENT_PLAN = SessionPlan(loaded_handles_mm=(12.0, 13.5, 15.0, 16.5, 18.0, 19.5, 21.0), samples_per_handle=16)
"""Force-index study: knob 12-21 mm (where the free tip is bent enough for eq 5.10's ratio),
the tip pressed into the wall head-on to 25° off it."""


def _see_state(imgs: list[np.ndarray], cfg: BenchConfig, method: str = "algorithm1") -> dict:
    """What the camera shows of one static state, averaged over its exposures: the curvature
    profile (s mm, 1/mm, on the common 0.5-mm grid: the last sample is the tip end) and the
    centerline with the marker tip pose (``slave.vision.tip_compliance.ShapeView``)."""
    from slave.vision.centerline import extract_centerline_detailed
    from slave.vision.markers import track_markers_detailed
    from slave.vision.tip_compliance import ShapeView
    cam, cath = cfg.camera, cfg.catheter
    cs = [extract_centerline_detailed(im, cam.mm_per_px, cam.base_px, method=method) for im in imgs]
    tips = [track_markers_detailed(im, cam.mm_per_px, cam.base_px).tip_pose(cath.tip_length, cath.marker_offsets[1])
            for im in imgs]
    n = min(len(c.s_mm) for c in cs) - 1
    return {"s_mm": cs[0].s_mm[:n], "kappa_per_mm": np.mean([c.curvature_per_mm[:n] for c in cs], axis=0),
            "view": ShapeView.mean_of(cs, tips)}


def force_index_samples(cfg: BenchConfig | None = None, plan: SessionPlan = EXPERIMENT_PLAN, seed: int = 0,
                        progress: Callable[[str], None] | None = None, frames: int = 4,
                        method: str = "algorithm1") -> list[dict]:
    """Force-deflection samples seen through the camera, for the force-index and sensor
    placement studies: per sample the handle (m), the measured force (N), the centerline
    curvature profiles (``slave.vision.extract_centerline``) in contact and free at the same
    handle state, and both states' centerline and marker tip pose (``view``, ``free_view``:
    ``ShapeView``), each averaged over ``frames`` exposures of the static state (camera noise
    down by √frames; the thesis used one image); ``method``: the centerline method."""
    cfg = load_bench_config() if cfg is None else cfg
    cfg = with_overrides(cfg, {"sim.step_s": plan.step_s, "sim.rod_period_s": 2 * plan.step_s})
    rng = np.random.default_rng(seed)
    out = []
    counts = PressCounts()
    total = len(plan.loaded_handles_mm) * plan.samples_per_handle
    for h_mm in plan.loaded_handles_mm:
        for _ in range(plan.samples_per_handle):
            angle = math.radians(rng.uniform(*plan.wall_angle_deg))
            pen = 1e-3 * rng.uniform(*plan.penetration_mm)
            sample, truth, free_imgs, imgs = press(cfg, h_mm * 1e-3, angle, pen, plan, seed + 1000 + len(out),
                                                   counts, frames=frames)
            c = _see_state(imgs if frames > 1 else [imgs], cfg, method)
            f = _see_state(free_imgs if frames > 1 else [free_imgs], cfg, method)
            out.append({"handle": sample["handle"], "force": sample["force"], "truth_force": truth["force"],
                        "s_mm": c["s_mm"], "kappa_per_mm": c["kappa_per_mm"], "view": c["view"],
                        "free_s_mm": f["s_mm"], "free_kappa_per_mm": f["kappa_per_mm"], "free_view": f["view"],
                        "converged": truth["converged"]})
            if progress:
                progress(f"force-index samples {len(out)}/{total}")
    return out


def force_index_study(samples: list[dict], flex_length: float, tip_length: float) -> dict:
    """Both force indices with per-range Gaussians, 2-fold cross-validated (the same folds):
    the tip-compliance index λ_C = |F̂| (``slave.vision.tip_compliance``; compliances fitted on
    the training fold; also read against the range bounds themselves, as it is a force) and
    eq 5.10's λ_F; then the sensor placement study (on λ_F's curvatures).
    ``flex_length``, ``tip_length``: the catheter's (m)."""
    from shared.units import GF
    from slave.vision import force_index as fi
    from slave.vision import placement
    from slave.vision import tip_compliance as tc
    force = np.array([s["force"] for s in samples], dtype=float)
    force_gf = np.hypot(force[:, 0], force[:, 1]) / GF
    ranges = fi.force_range(force_gf)
    folds = placement.folds(len(samples))
    bases = [tc.compliance_basis(s["view"], s["free_view"], flex_length, tip_length) for s in samples]
    post_c, lam_c, fits = tc.cross_validated_posteriors(bases, force, ranges, folds)
    P_c = fi.confusion_matrix(ranges, post_c.argmax(axis=1))
    # λ_C is a force: its own ranges are the force ranges (the Bayes decision under a
    # symmetric error of the estimate), besides the Gaussian-per-range rule of eq 5.11
    P_r = fi.confusion_matrix(ranges, fi.force_range_of_newtons(np.clip(lam_c, 0.0, None)))
    lam = np.array([fi.window_mean_curvature(s["s_mm"], s["kappa_per_mm"])
                    / fi.window_mean_curvature(s["free_s_mm"], s["free_kappa_per_mm"]) for s in samples])
    post = placement.cross_validated_posteriors(lam, ranges)
    P = fi.confusion_matrix(ranges, post.argmax(axis=1))
    shapes = [placement.ShapeSample(s["s_mm"], s["kappa_per_mm"], s["free_s_mm"], s["free_kappa_per_mm"], int(r))
              for s, r in zip(samples, ranges)]
    single = placement.single_point_study(shapes, np.arange(20.0, 55.1, 2.5))
    two = placement.two_point_study(shapes, 35.0, 50.0)
    err_gf = (lam_c - np.hypot(force[:, 0], force[:, 1])) / GF
    return {"n": len(samples), "n_per_range": np.bincount(ranges, minlength=3).tolist(),
            "force_gf_range": [float(force_gf.min()), float(force_gf.max())],
            "compliance": {"confusion": P_c.tolist(), "diagonal": np.diag(P_c).tolist(),
                           "confusion_bounds": P_r.tolist(), "diagonal_bounds": np.diag(P_r).tolist(),
                           "force_rmse_gf": float(np.sqrt(np.mean(err_gf ** 2))),
                           "folds": [{"slip_m_per_n": c.slip, "rotation_rad_per_nm": c.rotation, "ei_nm2": c.ei}
                                     for c in fits]},
            "confusion": P.tolist(), "diagonal": np.diag(P).tolist(),
            "single_point": single, "two_points": two}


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


def _stiffness_text(fold: dict) -> str:
    """One fold's compliances as stiffnesses (EI, base rotation, slip) for the study's printout."""
    def inv(c: float) -> float:
        return 1.0 / c if c > 0 else math.inf
    return (f"EI {fold['ei_nm2']:.3g} N·m², base {inv(fold['rotation_rad_per_nm']):.3g} N·m/rad, "
            f"slip {inv(fold['slip_m_per_n']):.3g} N/m")


def _main(argv: Sequence[str] | None = None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m sim.calibration_session",
                                 description="Calibration sessions and the force-index study on the simulated bench.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record", help="record a calibration session into a directory")
    rec.add_argument("out_dir")
    rec.add_argument("--samples-per-handle", type=int, default=SessionPlan.samples_per_handle)
    rec.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="bench parameter override")
    from sim.config import BENCHES
    rec.add_argument("--bench", default="default", metavar="NAME",
                     help=f"named bench configuration: {', '.join(BENCHES)} (default: default)")
    fis = sub.add_parser("force-index", help="force-range classification (tip-compliance index and eq 5.10) and "
                                             "sensor placement, two catheters (Tables 5.3-5.4, Fig. 5.18)")
    fis.add_argument("--samples-per-handle", type=int, default=EXPERIMENT_PLAN.samples_per_handle)
    fis.add_argument("--frames", type=int, default=4, help="exposures averaged per static state")
    fis.add_argument("--method", choices=("trace", "algorithm1"), default="trace",
                     help="centerline method for the curvature profiles (tube tracing: the more accurate "
                          "curvature at the steep sections of the bent tips, tests/test_vision_simframes.py)")
    fis.add_argument("--json", action="store_true")
    for p in (rec, fis):
        p.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    def progress(m: str) -> None:
        print(f"\r{m}   ", end="", file=sys.stderr, flush=True)

    from sim.config import parse_overrides
    if args.cmd == "record":
        from sim.config import load_bench
        cfg = with_overrides(load_bench(args.bench), parse_overrides(args.set))
        path = generate_session(args.out_dir, cfg, SessionPlan(samples_per_handle=args.samples_per_handle), args.seed,
                                progress=progress)
        print(file=sys.stderr)
        print(path)
        return 0
    from dataclasses import replace

    from slave.vision.force_index import TABLE_5_3, TABLE_5_4, format_confusion
    plan = replace(EXPERIMENT_PLAN, samples_per_handle=args.samples_per_handle)
    results = {}
    for name, overrides, table in (("catheter1", {}, TABLE_5_3), ("catheter2", SECOND_CATHETER, TABLE_5_4)):
        cfg = with_overrides(load_bench_config(), overrides)
        samples = force_index_samples(cfg, plan, args.seed, progress, args.frames, args.method)
        results[name] = force_index_study(samples, cfg.catheter.flex_length, cfg.catheter.tip_length)
        results[name]["overrides"] = overrides
        results[name]["method"] = args.method
        print(file=sys.stderr)
        if not args.json:
            r = results[name]
            ref = "thesis Table " + ("5.3" if table is TABLE_5_3 else "5.4")
            c = r["compliance"]
            print(f"{name} {args.method} (n={r['n']}, per range {r['n_per_range']})")
            print(format_confusion(np.array(c["confusion"]), np.array(table), "tip compliance |F|, Gaussians", ref))
            print("  the same |F| against the 15/35 gf bounds: "
                  + ", ".join(f"{lab} {v:.2f}" for lab, v in zip("ISE", c["diagonal_bounds"])))
            print("  fitted per training fold: " + "; ".join(_stiffness_text(f) for f in c["folds"])
                  + f"; |F| - measured {c['force_rmse_gf']:.2f} gf RMS (cross-validated)")
            print(format_confusion(np.array(r["confusion"]), np.array(table), "eq 5.10 curvature ratio", ref))
            sp, tp = r["single_point"], r["two_points"]
            print(f"  one sensing point: best at {sp['best_mm']:.1f} mm, correct {sp['best_rate']:.2f} "
                  f"(thesis: 45 mm, > 0.80); two points at 35 and 50 mm: best alpha {tp['best_alpha']:.2f}, "
                  f"correct {tp['best_rate']:.2f} (thesis: 0.57, 0.92)")
    if args.json:
        print(json.dumps(results, allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(_main())
