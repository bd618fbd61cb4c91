"""The simulated bench: device twins, contact statics, force sensor, tracker timing and truth."""
import math

import numpy as np
import pytest

from sim.config import load_bench_config, with_overrides
from sim.tissue import Fixed, Sinusoid
from sim.world import World, free_tip_pose, tissue_across_tip_path
from slave.devices import Actuator, DeviceError, ForceSensor, TipTracker

GF = 9.80665e-3


def wall_at(cfg, handle: float, depth: float, tilt: float = 0.0):
    return tissue_across_tip_path(cfg, handle, depth, tilt)


@pytest.fixture(scope="module")
def cfg():
    return load_bench_config()


def test_free_tip_pose_is_the_settled_world_state(cfg):
    w = World(cfg, seed=0, handle0=0.016, motion=Fixed(-0.1))       # tissue drawn back, out of reach
    w.advance(1.0)
    assert not w.truth().in_contact
    assert np.allclose(w.truth().tip, free_tip_pose(cfg, 0.016), atol=1e-9)


def test_default_bench_tissue_is_touched_beyond_15mm(cfg):
    w = World(cfg, seed=0, handle0=0.0145)
    w.advance(2.0)
    assert not w.truth().in_contact
    w.actuator.command(0.021, 0.02)
    w.advance(12.0)
    assert w.truth().in_contact and 25 * GF < w.truth().force_magnitude < 100 * GF


def test_twins_implement_the_slave_device_interfaces(cfg):
    w = World(cfg, seed=1)
    assert isinstance(w.actuator, Actuator)
    assert isinstance(w.force_sensor, ForceSensor)
    assert isinstance(w.tracker, TipTracker)
    assert w.camera_calibration == {"mm_per_px": cfg.camera.mm_per_px, "base_px": cfg.camera.base_px}


def test_stage_twin_keeps_travel_speed_and_acceleration_limits(cfg):
    w = World(cfg, seed=0)
    w.actuator.command(0.05, 1.0)                          # beyond travel, beyond speed limit
    positions = []
    for k in range(1, 2001):
        w.advance(k * 1e-3)
        positions.append(w.actuator.read().position)
    p = np.array(positions)
    v = np.diff(p) / 1e-3
    assert p.max() == pytest.approx(cfg.actuation.stage_max)
    assert v.max() <= cfg.actuation.max_speed * (1 + 1e-9)
    assert np.abs(np.diff(v)).max() <= 2 * cfg.actuation.max_accel * 1e-3 * (1 + 1e-6)
    assert not w.actuator.read().moving
    w.actuator.command(0.0, 0.004)
    w.advance(w.t + 1.0)
    assert w.actuator.read().position == pytest.approx(0.021 - 0.004 * 1.0, abs=2e-4)
    w.actuator.stop()
    at_stop = w.actuator.read().position
    w.advance(w.t + 0.5)
    assert abs(w.actuator.read().position - at_stop) <= 0.004 ** 2 / (2 * cfg.actuation.max_accel) + 1e-6
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="position"):
            w.actuator.command(bad, 0.01)
    with pytest.raises(ValueError, match="speed"):
        w.actuator.command(0.01, 0.0)
    w.actuator.fail("serial port gone")
    with pytest.raises(DeviceError):
        w.actuator.read()


def test_contact_force_is_tissue_stiffness_times_penetration_and_balances_the_rod(cfg):
    c = wall_at(cfg, 0.016, 0.004, tilt=0.3)
    w = World(c, seed=0, handle0=0.016)
    w.advance(5.0)
    tr = w.truth()
    assert tr.in_contact and tr.force_magnitude > 2 * GF
    n = np.array(c.tissue.normal)
    t = np.array([-n[1], n[0]])
    f = np.array(tr.contact_force)
    pen = float((np.array(c.tissue.point) - np.array(tr.tip[:2])) @ n)
    fn = float(f @ n)
    assert fn == pytest.approx(c.tissue.stiffness * pen, rel=1e-3)     # static: damping does no work
    assert abs(float(f @ t)) <= c.tissue.friction * fn * (1 + 1e-9)
    # the body in the sheath carries the moment of the tip force about the base point
    base = np.array([tr.base_slip, 0.0])
    lever = np.array(tr.tip[:2]) - base
    moment = lever[0] * f[1] - lever[1] * f[0]
    assert c.catheter.base_rot_stiffness * tr.base_rotation == pytest.approx(moment, rel=1e-6)
    # contact makes the tip angle differ from its free-space angle
    assert abs(tr.tip[2] - tr.free_tip_angle) > math.radians(2)


def test_force_grows_with_the_knob_and_vanishes_when_retracted(cfg):
    c = wall_at(cfg, 0.015, 0.0005)
    w = World(c, seed=0, handle0=0.015)
    forces = []
    for d in (0.015, 0.017, 0.019, 0.021):
        w.actuator.command(d, 0.02)
        w.advance(w.t + 8.0)
        forces.append(w.truth().force_magnitude)
    assert all(b > a for a, b in zip(forces, forces[1:]))
    w.actuator.command(0.0, 0.02)
    w.advance(w.t + 10.0)
    assert not w.truth().in_contact and w.truth().force_magnitude == 0.0


def test_force_sensor_reads_the_force_on_the_tissue_at_1khz_with_0p3gf_resolution(cfg):
    c = wall_at(cfg, 0.017, 0.003)
    w = World(c, seed=3, handle0=0.0)
    w.advance(0.5)
    w.force_sensor.bias()                                   # unloaded tare
    w.actuator.command(0.017, 0.02)
    w.advance(10.0)
    samples, stamps = [], []
    for k in range(1, 301):
        w.advance(10.0 + k * 1e-3)
        r = w.force_sensor.read()
        samples.append((r.fx, r.fy))
        stamps.append(r.stamp)
    s = np.array(samples)
    assert np.allclose(np.diff(stamps), 1e-3, atol=1e-9)
    q = c.force_sensor.resolution_n
    assert np.allclose(s / q, np.round(s / q), atol=1e-6)
    f_true = -np.array(w.truth().contact_force)
    assert np.linalg.norm(s.mean(axis=0) - f_true) < 0.5 * GF
    assert 0.02 * GF < s[:, 0].std() < 0.5 * GF


def test_tracker_delivers_30fps_with_one_to_two_frames_latency_near_truth(cfg):
    w = World(cfg, seed=5, handle0=0.0)
    w.actuator.command(0.021, 0.02)
    truth_at = {0: w.truth()}
    seen = {}
    for k in range(1, 1501):
        w.advance(k * 1e-3)
        truth_at[k] = w.truth()
        obs = w.tracker.latest()
        if obs is not None and round(obs.stamp, 6) not in seen:
            lag = w.t - obs.stamp                         # delivery latency of a new frame
            assert 1 / 30 - 1e-9 <= lag <= 2 / 30 + 1.5e-3
            seen[round(obs.stamp, 6)] = obs
        if obs is not None:
            assert w.t - obs.stamp <= 3 / 30 + 1.5e-3      # never older than latency + one period
    stamps = np.array(sorted(seen))
    assert len(stamps) >= 30                                # some arrive together with a newer one
    assert np.allclose(np.diff(stamps) * 30, np.round(np.diff(stamps) * 30), atol=1e-3)
    for stamp, obs in seen.items():
        exposed = truth_at[math.ceil(stamp * 1000 - 1e-6)]     # exposed at the first step at/after its stamp
        assert np.hypot(obs.tip[0] - exposed.tip[0], obs.tip[1] - exposed.tip[1]) < 0.6e-3
        assert abs(obs.tip[2] - exposed.tip[2]) < math.radians(3.0)   # 5 sigma: 0.3 px on markers 8 mm apart
    w.tracker.fail()
    with pytest.raises(DeviceError):
        w.tracker.latest()


def test_moving_tissue_drives_the_contact_force(cfg):
    c = wall_at(cfg, 0.017, 0.003)
    motion = Sinusoid(amplitude=0.003, freq_hz=0.5)
    w = World(c, seed=0, motion=motion, handle0=0.017)
    forces = []
    for k in range(1, 401):
        w.advance(5.0 + k * 0.01)
        tr = w.truth()
        assert tr.tissue_position == pytest.approx(float(motion.position(tr.t)))
        forces.append(tr.force_magnitude)
    f = np.array(forces)
    assert f.max() - f.min() > 3 * GF
    obs = w.tracker.latest()
    # the tissue's blue disc along the wall normal: the wall's rest height less the disc's depth, moved
    n = np.array(c.tissue.normal)
    rest = float(np.array(c.tissue.point) @ n) - c.tissue.marker_depth
    assert obs.tissue - rest == pytest.approx(float(motion.position(obs.stamp)), abs=0.2e-3)
    assert obs.tissue_reason is None


def test_truth_is_consistent_and_seeded(cfg):
    a, b = World(cfg, seed=7, handle0=0.012), World(cfg, seed=7, handle0=0.012)
    a.advance(0.3)
    b.advance(0.3)
    assert a.force_sensor.read() == b.force_sensor.read()
    tr = a.truth()
    assert np.allclose(tr.centerline[-1], tr.tip[:2])
    tip_start = tr.centerline[-2]
    for name, off in zip(("proximal", "distal"), cfg.catheter.marker_offsets):
        m = np.array(tr.markers[name])
        assert np.linalg.norm(m - tip_start) == pytest.approx(off, abs=1e-12)
    c = World(cfg, seed=8, handle0=0.012)
    c.advance(0.3)
    assert c.force_sensor.read() != a.force_sensor.read()


def test_rendered_camera_hands_over_frames_the_slave_frame_path_measures(cfg):
    from slave.frame_path import FrameTracker, FrameVisionConfig
    w = World(cfg, seed=2, vision=True, handle0=0.019)
    assert w.tracker is None                                   # no model observations on the rendered path
    cam = cfg.camera
    vision = FrameVisionConfig(cam.mm_per_px, cam.base_px,
                               tip_offset=cfg.catheter.tip_length - cfg.catheter.marker_offsets[1],
                               tissue_axis=math.atan2(cfg.tissue.normal[1], cfg.tissue.normal[0]))
    tracker = FrameTracker(w.camera, vision, threaded=False)
    w.advance(0.4)
    frame = w.camera.latest()
    assert frame.image.shape == (cam.height, cam.width, 3) and frame.stamp < w.t
    obs = tracker.latest()
    assert obs is not None and obs.stamp == frame.stamp
    tr = w.truth()                       # static handle: the pose at the exposure ~ now
    assert abs(obs.tip[2] - tr.tip[2]) < math.radians(1.0)
    assert np.hypot(obs.tip[0] - tr.tip[0], obs.tip[1] - tr.tip[1]) < 0.5e-3
    centre, _ = w.tissue_marker()
    assert obs.tissue == pytest.approx(float(centre @ np.array(cfg.tissue.normal)), abs=0.05e-3)
    w.camera.fail()
    with pytest.raises(DeviceError):
        tracker.latest()


def test_an_emulated_stage_carries_the_knob_rigidly(cfg):
    """Behind the hardware emulators the knob rides the emulated Zaber carriage (which has its
    own speed and acceleration limits): the World's handle is where the carriage is, at every
    1 kHz sync, not a second follower trailing it."""
    from sim.emulators.force_source import WorldWrench
    from sim.emulators.stage import StageModel, StageSpec
    spec = StageSpec()

    def follow(couple) -> tuple[float, float]:
        """(largest |knob − carriage|, largest carriage travel in one 1 ms step), m, while the
        carriage reverses between two targets 3 mm apart at its limits; ``couple(world,
        stage, t)`` brings the World to t with its knob on the carriage."""
        w = World(cfg, seed=0)
        stage = StageModel(spec, now=0.0)
        start = w.stage_state()[0]
        stage.set_position(start / spec.microstep_m, 0.0)
        stage.set_speed(0.02 / spec.microstep_m)
        stage.set_accel(0.2 / spec.microstep_m)
        gap = travel = 0.0
        for k in range(1, 3001):
            t = k * 1e-3
            if k % 400 == 1:
                stage.move_absolute((start + (3e-3 if (k // 400) % 2 == 0 else 0.0)) / spec.microstep_m, t)
            couple(w, stage, t)
            gap = max(gap, abs(w.stage_state()[0] - stage.position_m))
            travel = max(travel, abs(stage.velocity) * spec.microstep_m * 1e-3)
        return gap, travel

    benches: dict[int, WorldWrench] = {}

    def through_the_bench(w, stage, t):
        benches.setdefault(id(w), WorldWrench(w, stage)).sync(t)

    def with_the_worlds_own_law(w, stage, t):
        stage.update(t)
        w.command_stage(stage.position_m, cfg.actuation.max_speed)
        w.advance(t)

    gap, travel = follow(through_the_bench)
    assert gap <= travel + 1e-9  # within one step's travel
    assert travel > 1e-5  # and it did move at speed (≥ 10 mm/s)
    lag, _ = follow(with_the_worlds_own_law)  # why drive_stage exists: the World's law trails it
    assert lag > 10 * gap
