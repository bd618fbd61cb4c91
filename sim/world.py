"""The simulated bench: catheter, actuation, moving tissue and sensors, stepped in time.

``World(cfg, seed, motion, vision)`` integrates with a fixed internal step (``cfg.sim.step_s``,
1 ms): each step moves the stage toward its streamed command, advances the pull-wire chain,
and samples the force sensor (1 kHz). The rod is quasi-static (its dynamics are much faster
than the handle's); its static equilibrium against the tissue is solved every
``cfg.sim.rod_period_s`` (2 ms) by warm-started Newton and held between solves (zero-order
hold; the tissue damping term uses that period). Out of contact, when the unloaded shape does
not reach the wall, the unloaded shape *is* the equilibrium and no Newton iteration is needed.
Only the distal end of the rigid tip touches the tissue (point contact, as in the thesis),
unless ``tissue.side_contact`` gives its proximal end a contact too (the side of the tip lying
on the tissue); ``tissue.model`` picks the wall's normal law (:func:`sim.soft_tissue.make_contact`).
A rod solve that does not converge is retried (damped Newton, load stepping in substeps from the
last converged state); one that still fails leaves the last converged state recorded, flagged
(``Truth.converged``) and counted (``solve_stats``).

This module is part of the plant: it imports only :mod:`shared` and the plant's own modules
(see :mod:`sim`). Its in-process device twins deliver the data types of :mod:`shared.devices`
and implement the slave's device interfaces structurally:

* ``world.actuator`` — the stage (travel, speed and acceleration limits of ``cfg.actuation``),
* ``world.force_sensor`` — Nano17-like, under the tissue: it reads the force the catheter
  exerts *on the tissue* (= −contact force on the catheter), base frame, with offset, drift,
  noise and ~0.3 gf quantisation,
* ``world.strain_sensor`` — the optical strain sensor of ch. 4 (:mod:`sim.strain_sensor`): two
  fibre voltages from the rod's bending at the proximal end of the rigid tip, 1 kHz DAQ,
* ``world.camera`` (``vision=True``) — rendered frames (:class:`shared.devices.Frame`) at
  ``cfg.camera.fps`` with 1-2 frames of delivery latency; the slave's own vision turns them
  into tip and tissue observations. The tissue carries a blue disc marker (``cfg.tissue.marker_*``),
* ``world.tracker`` (``vision=False``, the fast path) — no frames: a measurement model of what
  the slave's vision returns from such frames (see :class:`SimTipTracker`).

The twins read and drive the bench through the World's public interface (``stage_state``,
``command_stage``, ``contact_force``, ``rod_state``, ``markers``, ``tissue_marker``, ``render``); behind the
hardware emulators ``drive_stage`` moves the knob with the emulated carriage instead. The stage and
the camera clock run at the 1 ms step; the wire chain advances with the rod (it is smooth on
that scale); force-sensor samples are computed when read, on their 1 kHz grid. Each twin has
``fail(reason)`` to make it raise :class:`shared.devices.DeviceError` (a lost device), for
safety scenarios. Everything random is drawn from ``seed``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from shared.devices import DeviceError, Frame, StageState, TipObservation, Wrench
from sim.actuation import WireChain, joint_weights, stage_step_scalar
from sim.camera import CameraConfig, FrameDelay
from sim.config import BenchConfig
from sim.soft_tissue import make_contact
from sim.force_sensor import ForceSensorModel
from sim.rod import Rod
from sim.strain_sensor import FIBRES, StrainSensorConfig, StrainSensorModel
from shared.analog import AnalogSample


class MotionLike(Protocol):
    def position(self, t: Any) -> Any: ...


class _Still:
    def position(self, t: Any) -> Any:
        return 0.0 * np.asarray(t, dtype=float)


@dataclass(frozen=True)
class Truth:
    """Ground truth of the bench at one instant (SI, base frame)."""

    t: float
    handle: float
    """Stage (knob) position, m."""
    handle_target: float
    """Stage command being tracked, m."""
    tip: tuple[float, float, float]
    """Distal end of the rigid tip (x, y, phi), m, m, rad."""
    free_tip_angle: float
    """Tip angle the same wire state gives in free space, rad."""
    contact_force: tuple[float, float]
    """Force of the tissue on the catheter, N."""
    force_magnitude: float
    in_contact: bool
    tissue_position: float
    """Tissue motion offset along its normal, m."""
    centerline: np.ndarray = field(compare=False)
    """(N+2)×2 nodes from the base point to the distal end of the rigid tip, m."""
    markers: dict[str, tuple[float, float]] = field(compare=False)
    """Centroids of the proximal and distal red markers, m."""
    sliding: bool = False
    """The tip slides on the tissue (Coulomb limit reached)."""
    base_rotation: float = 0.0
    """Rotation of the body in the sheath, rad."""
    base_slip: float = 0.0
    """Axial slip of the body in the sheath, m."""
    converged: bool = True
    """The recorded rod state is the equilibrium of the current inputs. False when the last
    rod solve failed even after its retries: the state is then the last converged one (an
    equilibrium of earlier inputs), not the current one."""
    side_force: tuple[float, float] = (0.0, 0.0)
    """Part of ``contact_force`` acting on the side of the rigid tip (its proximal end), N
    (with ``tissue.side_contact``)."""
    rest_angles: np.ndarray | None = field(default=None, compare=False)
    """Joint rest angles α_j (rad) the recorded rod state is in equilibrium with (for checks
    of its moment balance)."""


def build_rod(cfg: BenchConfig) -> Rod:
    """The catheter rod of a bench configuration."""
    c = cfg.catheter
    return Rod(c.flex_length, c.ei, c.segments, tip_length=c.tip_length,
               base_rot_stiffness=c.base_rot_stiffness, base_slip_stiffness=c.base_slip_stiffness)


def build_chain(cfg: BenchConfig, rod: Rod, shape: tuple[int, ...] = (), d0: float | np.ndarray = 0.0) -> WireChain:
    """The pull-wire chain for ``rod`` (optionally a batch of ``shape``)."""
    w = joint_weights(rod.s_joint, rod.cell, cfg.catheter)
    return WireChain(cfg.actuation, rod.s_joint, w, cfg.catheter.flex_length, shape=shape, d0=d0)


class World:
    """The bench; see the module docstring. ``motion``: an object with ``position(t) -> m``
    (a :mod:`sim.tissue` motion), the tissue's offset along its normal (positive toward the
    catheter); None = still. ``handle0``: knob position (m) at t = 0, reached by a slow push
    and settled (wire chain at rest)."""

    def __init__(self, cfg: BenchConfig, seed: int = 0, motion: MotionLike | None = None,
                 vision: bool = False, handle0: float = 0.0, strain: StrainSensorConfig | None = None) -> None:
        self.cfg = cfg
        self.motion = motion if motion is not None else _Still()
        self.vision = bool(vision)
        self._rng = np.random.default_rng(seed)
        self.rod = build_rod(cfg)
        a = cfg.actuation
        if not a.stage_min <= handle0 <= a.stage_max:
            raise ValueError(f"handle0 must be within the stage travel, got {handle0!r}")
        self.chain = build_chain(cfg, self.rod, d0=handle0)
        self.contact = make_contact(cfg.tissue)
        self.side_contact = make_contact(cfg.tissue) if cfg.tissue.side_contact else None
        """Contact of the proximal end of the rigid tip (its side) with the tissue, if enabled."""
        self._side_state = None
        self._step = cfg.sim.step_s
        self._rod_every = cfg.sim.rod_every
        self._k = 0                                   # steps taken
        self.t = 0.0
        self._stage_pos = float(handle0)
        self._stage_vel = 0.0
        self._stage_target = float(handle0)
        self._stage_speed = a.max_speed
        self._stage_driven = False
        """True once an external carriage drives the stage (``drive_stage``)."""
        self._q = self.rod.free_angles(self.chain.alpha(), float(self.chain.slip0))
        self._force = np.zeros(2)
        self._contact_state = None
        self.solve_stats = {"solves": 0, "newton_solves": 0, "iterations": 0, "retried": 0, "recovered": 0,
                            "failed": 0}
        """Rod solves: all, those needing Newton, its iterations; solves that did not converge
        at first (``retried``), of which converged by a retry (``recovered``) or not
        (``failed``: the recorded state is then the last converged one, ``Truth.converged``
        False)."""
        self._converged = True
        self._solved = (self.chain.alpha(), float(self.chain.slip0), float(self.motion.position(0.0)))
        # the draws' order is fixed: every seeded run reproduces its noise
        sensor_rng = np.random.default_rng(self._rng.integers(2**63))
        camera_rng = np.random.default_rng(self._rng.integers(2**63))
        self._render_rng = np.random.default_rng(self._rng.integers(2**63))
        delay = FrameDelay(cfg.camera, np.random.default_rng(self._rng.integers(2**63)))
        self._next_frame_k = 1
        self.actuator = SimActuator(self)
        self.force_sensor = SimForceSensor(self, ForceSensorModel(cfg.force_sensor, sensor_rng))
        self.camera: SimCamera | None = SimCamera(self, delay) if self.vision else None
        self.tracker: SimTipTracker | None = None if self.vision else SimTipTracker(self, delay, camera_rng)
        self.strain_sensor = SimStrainSensor(self, strain or StrainSensorConfig(),
                                             np.random.default_rng(self._rng.integers(2**63)))  # drawn last
        self._solve_rod()
        self._expose()

    # ---- time -------------------------------------------------------------------------
    def advance(self, t: float) -> None:
        """Integrate up to time ``t`` (s) in fixed steps (a no-op if ``t`` is not ahead)."""
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        n = int(math.floor((t - self.t) / self._step + 1e-9))
        a = self.cfg.actuation
        amax = a.max_accel
        every = self._rod_every
        dt = self._step
        fps = self.cfg.camera.fps
        if self._stage_driven and n > 0:  # the carriage's travel, spread evenly over the steps
            drive_step = (self._stage_target - self._stage_pos) / n
            self._stage_vel = drive_step / dt
        for _ in range(max(n, 0)):
            if self._stage_driven:
                self._stage_pos += drive_step
            else:
                self._stage_pos, self._stage_vel = stage_step_scalar(self._stage_pos, self._stage_vel,
                                                                     self._stage_target, self._stage_speed, amax, dt)
            self._k += 1
            self.t = self._k * dt
            if self._k % every == 0:
                self.chain.step(self._stage_pos, dt * every)
                self._solve_rod()
            if self._next_frame_k / fps <= self.t + 1e-12:
                self._expose()

    def _solve_rod(self) -> None:
        alpha = self.chain.alpha()
        offset = float(self.motion.position(self.t))
        dt = self._step * self._rod_every
        for c in self._contacts:
            c.begin(offset, dt)
        slip0 = float(self.chain.slip0)
        q_free = self.rod.free_angles(alpha, slip0)
        free_tip = self.rod.tip_pose(q_free)
        self.solve_stats["solves"] += 1
        was_in_contact = self._in_contact()
        # Out of contact, the rest shape is the equilibrium if its tip is outside the tissue.
        # In contact, the tip cannot jump through the wall to another equilibrium: Newton from
        # the previous (warm) solution follows the branch the bench is on.
        if not was_in_contact and self.contact.gap(free_tip[:2]) >= 0.0 and \
                (self.side_contact is None or self.side_contact.gap(self.rod.tip_base(q_free)) >= 0.0):
            q, tip = q_free, free_tip
        else:
            q0 = self._q if was_in_contact else q_free
            sol = self.rod.solve(alpha, self.contact.load, q0=q0, slip0=slip0, tol=self.cfg.sim.newton_tol,
                                 max_iter=self.cfg.sim.newton_max_iter, side_load=self._side_load)
            self.solve_stats["newton_solves"] += 1
            self.solve_stats["iterations"] += sol.iterations
            if not sol.converged:
                self.solve_stats["retried"] += 1
                sol = self._retry_solve(alpha, slip0, offset, dt)
            if sol is None:
                # No equilibrium found: the recorded state stays the last converged one, flagged.
                self.solve_stats["failed"] += 1
                self._converged = False
                return
            q, tip = sol.q, sol.tip
        self._q = q
        self._converged = True
        self._solved = (alpha, slip0, offset)
        self._commit(q, tip)

    def _commit(self, q: np.ndarray, tip: np.ndarray) -> None:
        """Record an equilibrium ``q`` (tip pose ``tip``): its contact states and force."""
        self._contact_state, self._side_state = self._commit_contacts(q, tip)
        self._force = self._contact_state.force
        if self._side_state is not None:
            self._force = self._force + self._side_state.force

    def _commit_contacts(self, q: np.ndarray, tip: np.ndarray) -> tuple:
        """Commit the contacts' states at ``q`` (tip pose ``tip``): (tip end's, side's or None)."""
        side = None if self.side_contact is None else self.side_contact.commit(self.rod.tip_base(q))
        return self.contact.commit(tip[:2]), side

    def _in_contact(self) -> bool:
        return any(cs is not None and cs.in_contact for cs in (self._contact_state, self._side_state))

    @property
    def _contacts(self) -> tuple:
        return (self.contact,) if self.side_contact is None else (self.contact, self.side_contact)

    @property
    def _side_load(self):
        return None if self.side_contact is None else self.side_contact.load

    RETRIES = ((1, False, 4), (1, True, 1), (4, True, 1))
    """Retries of a rod solve that did not converge, in order: (substeps the rod period is cut
    into, damped Newton, iteration budget in multiples of ``sim.newton_max_iter``) — a longer
    plain Newton (a deep first contact converges slowly), damped Newton, then load stepping.
    While solves keep failing (no equilibrium near: stick-slip at the buckling load) the
    longer plain Newton, already tried when the failures began, is skipped."""

    def _retry_solve(self, alpha: np.ndarray, slip0: float, offset: float, dt: float):
        """Load stepping from the last converged state: the rest angles, base slip rest
        position and tissue offset go from their last converged values to the new ones in
        ``n`` substeps (each a contact step of ``dt``/n, committed), damped Newton in each
        (:meth:`sim.rod.Rod.solve`, damped with ``line_search``), for each try of
        :data:`RETRIES` until one sequence converges throughout (the budgets are small: where
        no equilibrium exists, the solves that follow fail too until the load changes). Returns the last substep's solution (the contact states committed up to
        the substep before it, which the caller commits), or None with the contact states as
        before the solve."""
        saved = [c.save() for c in self._contacts]
        a0, s0, z0 = self._solved
        sim = self.cfg.sim
        for n, damped, budget in (self.RETRIES if self._converged else self.RETRIES[1:]):
            for c, st in zip(self._contacts, saved):
                c.restore(st)
            q = self._q
            sol = None
            for i in range(1, n + 1):
                f = i / n
                for c in self._contacts:
                    c.begin(z0 + f * (offset - z0), dt / n)
                sol = self.rod.solve(a0 + f * (alpha - a0), self.contact.load, q0=q, slip0=s0 + f * (slip0 - s0),
                                     tol=sim.newton_tol, max_iter=budget * sim.newton_max_iter, line_search=damped,
                                     step_tol=0.0,                # a retry converges on its residual alone
                                     side_load=self._side_load)
                self.solve_stats["iterations"] += sol.iterations
                if not sol.converged:
                    break
                q = sol.q
                if i < n:
                    self._commit_contacts(sol.q, sol.tip)
            if sol is not None and sol.converged:
                self.solve_stats["recovered"] += 1
                return sol
        for c, st in zip(self._contacts, saved):
            c.restore(st)
            c.begin(offset, dt)
        return None

    def _expose(self) -> None:
        stamp = self._next_frame_k / self.cfg.camera.fps if self._k else 0.0
        if self._k:
            self._next_frame_k += 1
        (self.camera or self.tracker).expose(stamp)

    # ---- the public interface the device twins use -------------------------------------
    def stage_state(self) -> tuple[float, float, float]:
        """(position m, velocity m/s, target m) of the stage now."""
        return self._stage_pos, self._stage_vel, self._stage_target

    def drive_stage(self, position: float) -> None:
        """Move the stage rigidly with an external carriage (an emulated Zaber stage, which has
        speed and acceleration limits of its own): the next ``advance`` takes it to
        ``position`` (m, clamped to the travel) in equal steps, and it rests there after. The
        World's own stage law (``command_stage``) would add a second lag that no bench has: a
        follower with the same limits trails a carriage near those limits by a good part of a
        millimetre, and the slave, reading the carriage, would misjudge the knob by that much."""
        a = self.cfg.actuation
        self._stage_driven = True
        self._stage_target = min(max(float(position), a.stage_min), a.stage_max)

    def command_stage(self, target: float, speed: float | None = None) -> None:
        """Track ``target`` (m, clamped to the travel) at ≤ ``speed`` (m/s, capped at the limit;
        None keeps the current speed) with the World's own stage law (ends ``drive_stage``)."""
        a = self.cfg.actuation
        self._stage_driven = False
        self._stage_target = min(max(float(target), a.stage_min), a.stage_max)
        if speed is not None:
            self._stage_speed = min(float(speed), a.max_speed)

    @property
    def contact_force(self) -> np.ndarray:
        """Force of the tissue on the catheter now (held between rod solves), N, base frame."""
        return self._force.copy()

    def rod_state(self) -> tuple[np.ndarray, float]:
        """(the rod's unknowns q = [δ, ψ, θ_1..θ_N, θ_t] now, its segment length m): what a sensor
        on the catheter body responds to (:mod:`sim.rod`)."""
        return self._q.copy(), self.rod.h

    def tissue_marker(self) -> tuple[np.ndarray, float]:
        """(centre m, diameter m) of the blue disc marker on the tissue now: it moves with the
        tissue (``cfg.tissue.marker_offset`` along the surface, ``marker_depth`` behind it)."""
        tc = self.cfg.tissue
        point, n = self.tissue_surface()
        t = np.array([-n[1], n[0]])
        return point + tc.marker_offset * t - tc.marker_depth * n, tc.marker_diameter

    # ---- truth ------------------------------------------------------------------------
    def markers(self, q: np.ndarray | None = None) -> dict[str, tuple[float, float]]:
        """Red marker centroids (m) for unknowns ``q`` (default: current)."""
        q = self._q if q is None else q
        pts = self.rod.point_on_tip(q, np.array(self.cfg.catheter.marker_offsets))
        return {"proximal": (float(pts[0, 0]), float(pts[0, 1])), "distal": (float(pts[1, 0]), float(pts[1, 1]))}

    def truth(self) -> Truth:
        """Ground truth now."""
        tip = self.rod.tip_pose(self._q)
        cs = self._contact_state
        return Truth(
            t=self.t, handle=self._stage_pos, handle_target=self._stage_target,
            tip=(float(tip[0]), float(tip[1]), float(tip[2])),
            free_tip_angle=float(self.chain.free_tip_angle()),
            contact_force=(float(self._force[0]), float(self._force[1])),
            force_magnitude=float(np.hypot(*self._force)),
            in_contact=self._in_contact(),
            tissue_position=float(self.motion.position(self.t)),
            centerline=self.rod.centerline(self._q), markers=self.markers(),
            sliding=any(c is not None and c.sliding for c in (cs, self._side_state)),
            base_rotation=float(self._q[1]), base_slip=float(self._q[0]),
            converged=self._converged, rest_angles=np.array(self._solved[0]),
            side_force=(0.0, 0.0) if self._side_state is None else
            (float(self._side_state.force[0]), float(self._side_state.force[1])),
        )

    def truth_centerline(self) -> np.ndarray:
        """(N+2)×2 nodes from the base point to the distal end of the rigid tip now, m."""
        return self.rod.centerline(self._q)

    @property
    def camera_calibration(self) -> dict[str, Any]:
        """What a camera calibration yields: ``{"mm_per_px", "base_px"}``."""
        return self.cfg.camera.calibration()

    def tissue_surface(self) -> tuple[np.ndarray, np.ndarray]:
        """(point, outward normal) of the tissue surface now, m."""
        return self.contact.surface_point(), self.contact.n.copy()

    def render(self, rng: np.random.Generator | None = None, blur: bool = True):
        """Camera frame of the current state: ``(bgr 480×640×3 uint8, sim.render.FrameTruth)``.
        ``rng`` None uses the world's own noise source."""
        from sim.render import render_frame
        return render_frame(**self.scene(), camera=self.cfg.camera, rng=self._render_rng if rng is None else rng,
                            blur=blur)

    def scene(self) -> dict[str, Any]:
        """What a camera frame of the current state shows: the keyword arguments of
        :func:`sim.render.render_frame` other than the camera, noise and blur (a snapshot, so a
        frame can be drawn while the world moves on), in the camera's image plane
        (``CameraConfig.project``: the bending plane seen foreshortened when it is tilted)."""
        cath, cam = self.cfg.catheter, self.cfg.camera
        point, normal = self.tissue_surface()
        centre, diameter = self.tissue_marker()
        return {"centerline": cam.project(self.rod.centerline(self._q)), "tip_length": cath.tip_length,
                "diameter": cath.diameter, "markers": self.seen_markers(),
                "tissue": (cam.project(point), cam.project_normal(normal)),
                "tissue_marker": (cam.project(centre), diameter), "stamp": self.t}

    def seen_markers(self) -> dict[str, tuple[float, float]]:
        """Marker centroids (m) in the camera's image plane (``CameraConfig.project``)."""
        cam = self.cfg.camera
        return {k: tuple(float(v) for v in cam.project(np.array(p))) for k, p in self.markers().items()}


class _DeviceTwin:
    """What every device twin shares: ``fail(reason)`` makes each further call raise
    :class:`DeviceError` (a lost device), ``close()`` ends it. ``device`` names it in the error."""

    device = "device"
    default_fault = "device lost"

    def __init__(self) -> None:
        self._fault: str | None = None
        self._closed = False

    def _check(self) -> None:
        if self._closed:
            raise DeviceError(f"{self.device} closed")
        if self._fault is not None:
            raise DeviceError(f"{self.device}: {self._fault}")

    def close(self) -> None:
        self._closed = True

    def fail(self, reason: str | None = None) -> None:
        self._fault = self.default_fault if reason is None else reason


class SimActuator(_DeviceTwin):
    """Stage twin (implements the slave's ``Actuator`` interface)."""

    device = "actuator"

    def __init__(self, world: World) -> None:
        super().__init__()
        self._w = world

    def read(self) -> StageState:
        self._check()
        pos, vel, target = self._w.stage_state()
        moving = abs(vel) > 0.0 or abs(target - pos) > 1e-9
        return StageState(position=pos, moving=moving, stamp=self._w.t)

    def command(self, position: float, speed: float) -> None:
        """Move toward ``position`` (m, clamped to the travel) at ≤ ``speed`` (m/s, capped at the limit)."""
        self._check()
        if not (isinstance(position, (int, float)) and math.isfinite(position)):
            raise ValueError(f"position must be a finite number of metres, got {position!r}")
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive finite number of m/s, got {speed!r}")
        self._w.command_stage(position, speed)

    def stop(self) -> None:
        """Decelerate at the acceleration limit to a stop."""
        self._check()
        pos, v, _ = self._w.stage_state()
        amax = self._w.cfg.actuation.max_accel
        self._w.command_stage(pos + math.copysign(v * v / (2 * amax), v))

    def fail(self, reason: str | None = None) -> None:
        """Make every further call raise DeviceError (the stage froze where it was)."""
        super().fail(reason)
        pos, _, _ = self._w.stage_state()
        self._w.command_stage(pos)


class SimForceSensor(_DeviceTwin):
    """Force sensor twin under the tissue (implements the slave's ``ForceSensor`` interface)."""

    device = "force sensor"

    def __init__(self, world: World, model: ForceSensorModel) -> None:
        super().__init__()
        self._w = world
        self._model = model
        self._period = 1.0 / world.cfg.force_sensor.rate_hz
        self._latest: Wrench | None = None

    def _sample(self) -> Wrench:
        """The newest sample: on the 1/rate grid, at or before now (computed when asked for;
        the force is held between rod solves, so it is the current one)."""
        stamp = math.floor(self._w.t / self._period + 1e-9) * self._period
        if self._latest is None or stamp > self._latest.stamp + 1e-12:
            reading = self._model.sample(-self._w.contact_force, stamp)
            self._latest = Wrench(fx=float(reading[0]), fy=float(reading[1]), fz=float(reading[2]), stamp=stamp)
        return self._latest

    def read(self) -> Wrench | None:
        """Newest 1 kHz sample (force the catheter exerts on the tissue, N, base frame)."""
        self._check()
        return self._sample()

    def bias(self) -> None:
        """Tare at the current load (RDT bias)."""
        if self._closed or self._fault is not None:
            raise DeviceError("force sensor unavailable")
        self._sample()
        self._model.tare()
        self._latest = None


class SimStrainSensor(_DeviceTwin):
    """Optical strain sensor twin (implements the slave's ``AnalogSource`` interface): the newest
    DAQ sample of the fibre voltages (V), on the sensor's sample grid at or before now."""

    channels = FIBRES
    device = "strain sensor"

    def __init__(self, world: World, cfg: StrainSensorConfig, rng: np.random.Generator) -> None:
        super().__init__()
        self._w = world
        self.model = StrainSensorModel(cfg, rng, world.rod_state()[1])
        self._period = 1.0 / cfg.rate_hz
        self._latest: AnalogSample | None = None

    def read(self) -> AnalogSample | None:
        self._check()
        stamp = math.floor(self._w.t / self._period + 1e-9) * self._period
        if self._latest is None or stamp > self._latest.stamp + 1e-12:
            v = self.model.sample(self._w.rod_state()[0], stamp)
            self._latest = AnalogSample(volts=(float(v[0]), float(v[1])), stamp=stamp)
        return self._latest


class _DelayedCamera(_DeviceTwin):
    """A camera twin: what each exposure yields, delivered 1-2 frames later (``FrameDelay``)."""

    device = "camera"
    default_fault = "camera lost"

    def __init__(self, world: World, delay: FrameDelay) -> None:
        super().__init__()
        self._w = world
        self._delay = delay
        self.frames = 0

    def latest(self) -> Any:
        """The newest delivered exposure, or None before the first."""
        self._check()
        got = self._delay.latest(self._w.t)
        return None if got is None else got[1]


class SimCamera(_DelayedCamera):
    """Camera twin (implements :class:`shared.devices.FrameSource`): a rendered frame of the
    bench at each exposure, delivered 1-2 frames later. It hands over images only; the slave's
    vision measures the tip and the tissue in them."""

    def expose(self, stamp: float) -> None:
        """Render the exposure at ``stamp`` (the world's current state) and queue its delivery."""
        bgr, _ = self._w.render()
        self._delay.push(stamp, Frame(image=bgr, stamp=stamp, index=self.frames))
        self.frames += 1


class SimTipTracker(_DelayedCamera):
    """The fast camera path (implements the slave's ``TipTracker`` interface): no frames are
    rendered; each exposure yields what the slave's vision returns from such a frame, as a
    measurement model.

    Model: the two red marker centroids and the tissue's blue disc centroid, each with
    independent Gaussian pixel noise of σ = ``cfg.camera.marker_noise_px`` (no bias); the tip
    pose from the marker centroids as the slave's vision computes it (distal marker plus the
    rest of the rigid tip along the marker line); no observation when a tip marker is out of the
    image; no tissue position (``tissue_reason`` says why) when the blue disc is out of the image
    or the catheter passes over it. The tissue position is the disc's centroid along the tissue's
    motion axis, the same quantity the slave derives from its vision's disc centroid. The noise is
    at least the rendered path's error (a test checks it), so this model is conservative. ``shape``
    is the rod's centerline, standing in for the vision's sub-pixel centerline extraction; the
    slave only displays it (viewer) and never estimates from it."""

    def __init__(self, world: World, delay: FrameDelay, rng: np.random.Generator) -> None:
        super().__init__(world, delay)
        self._rng = rng
        self.lost = 0

    def expose(self, stamp: float) -> None:
        """Observe the exposure at ``stamp`` (the world's current state) and queue its delivery."""
        self._delay.push(stamp, self._observe(stamp))

    def _observe(self, stamp: float) -> TipObservation | None:
        w = self._w
        cam = w.cfg.camera
        cath = w.cfg.catheter
        self.frames += 1
        sigma = cam.marker_noise_px * cam.metres_per_px
        m = w.seen_markers()                                 # as the camera sees them (CameraConfig.project)
        noise = self._rng.normal(0.0, sigma, (2, 2))
        prox = np.asarray(m["proximal"]) + noise[0]
        dist = np.asarray(m["distal"]) + noise[1]
        if not _inside(cam.to_px(np.stack([prox, dist])), cam.width, cam.height):
            self.lost += 1
            return None
        d = dist - prox
        phi = math.atan2(d[1], d[0])
        tip = dist + (cath.tip_length - cath.marker_offsets[1]) * np.array([math.cos(phi), math.sin(phi)])
        centre, diameter = w.tissue_marker()
        centre = cam.project(centre)
        _, n = w.tissue_surface()
        along_n = float(centre @ n) + float(self._rng.normal(0.0, sigma))
        reason = _tissue_marker_hidden(centre, diameter, w, cam)
        tissue = along_n if reason is None else None
        return TipObservation(tip=(float(tip[0]), float(tip[1]), phi), stamp=stamp, tissue=tissue,
                              shape=cam.project(w.truth_centerline()), tissue_reason=reason)


def _tissue_marker_hidden(centre: np.ndarray, diameter: float, w: World, cam: CameraConfig) -> str | None:
    """Why the tissue's disc would not be seen in a frame (None: it would be)."""
    r_px = 0.5 * diameter / cam.metres_per_px
    u, v = cam.to_px(centre)
    if not (r_px <= u <= cam.width - 1 - r_px and r_px <= v <= cam.height - 1 - r_px):
        return "tissue marker outside the image"
    line = cam.project(w.truth_centerline())                 # centre is in the image plane too
    seg = line[1:] - line[:-1]
    f = np.clip(((centre - line[:-1]) * seg).sum(axis=1) / np.maximum((seg * seg).sum(axis=1), 1e-18), 0.0, 1.0)
    gap = np.hypot(*(line[:-1] + f[:, None] * seg - centre).T).min()
    if gap < 0.5 * (diameter + w.cfg.catheter.diameter):
        return "tissue marker hidden by the catheter"
    return None


def free_tip_pose(cfg: BenchConfig, handle: float) -> np.ndarray:
    """Free-space pose [x, y, phi] of the tip after a slow push to ``handle`` (m), settled."""
    rod = build_rod(cfg)
    chain = build_chain(cfg, rod, d0=handle)
    return rod.tip_pose(rod.free_angles(chain.alpha(), float(chain.slip0)))


def tissue_across_tip_path(cfg: BenchConfig, handle: float, depth: float = 0.0, tilt: float = 0.0) -> BenchConfig:
    """``cfg`` with the tissue wall placed across the free tip's path: touching (``depth`` = 0)
    or ``depth`` (m) beyond the free tip after a slow push to ``handle`` (m), its normal facing
    the tip's motion as the knob advances, rotated by ``tilt`` (rad). Further pushing presses
    the tip into the tissue, as on the thesis bench (tissue under the tip)."""
    from sim.config import with_overrides
    p0 = free_tip_pose(cfg, handle)[:2]
    p1 = free_tip_pose(cfg, handle + 2e-4)[:2]
    v = (p1 - p0) / np.linalg.norm(p1 - p0)
    c, s = math.cos(tilt), math.sin(tilt)
    n = -np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
    point = p0 + depth * n                                   # penetration (c0 − P)·n = depth
    return with_overrides(cfg, {"tissue.point": [float(point[0]), float(point[1])],
                                "tissue.normal": [float(n[0]), float(n[1])]})


def _inside(px: np.ndarray, width: int, height: int) -> bool:
    return bool(np.all((px[:, 0] >= 0) & (px[:, 0] <= width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= height - 1)))


__all__ = ["World", "Truth", "SimActuator", "SimForceSensor", "SimStrainSensor", "SimCamera", "SimTipTracker", "build_rod", "build_chain",
           "free_tip_pose", "tissue_across_tip_path"]
