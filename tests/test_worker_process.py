"""Frame work in a worker process, driven for real: a forked process that opens the camera
(a video of the simulator's rendered frames, decoded by OpenCV in that process) and runs the
slave's vision; the per-frame force estimate in a process of its own, fed the loop's handle
samples; and each worker's death (SIGKILL) as a latched fault whose reset is refused until
the worker is back. No timing is asserted: waits only have generous deadlines."""
from __future__ import annotations

import math
import os
import signal
import time

import cv2
import numpy as np
import pytest

from shared.contract.targets import Command, CommandKind, Mode, ServoTarget
from shared.units import GF
from sim.config import load_bench_config
from sim.world import World
from slave import safety
from slave.core import SlaveCore
from slave.devices import DeviceError
from slave.drivers.camera import CameraTipTracker, CaptureConfig
from slave.worker import LatestWorker, WorkerLost


def wait_until(predicate, timeout=10.0, step=0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False


@pytest.fixture(scope="module")
def rendered_video(tmp_path_factory):
    """A lossless video (FFV1) of frames the simulator rendered at two handle positions, with
    the render's truth of the tip (the independent reference)."""
    cfg = load_bench_config()
    path = tmp_path_factory.mktemp("frames") / "bench.avi"
    cam = cfg.camera
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (cam.width, cam.height))
    assert writer.isOpened()
    truths = []
    for handle in (0.012, 0.017):
        img, truth = World(cfg, seed=0, handle0=handle).render()
        for _ in range(8):
            writer.write(img)
        truths.append(truth)
    writer.release()
    return path, cfg, truths


def camera_tracker(path, cfg):
    cam = cfg.camera
    axis = math.atan2(cfg.tissue.normal[1], cfg.tissue.normal[0])
    capture = CaptureConfig(source=str(path), loop=True, stale_after=0.5)
    return CameraTipTracker(capture, cam.mm_per_px, cam.base_px,
                            tip_offset=cfg.catheter.tip_length - cfg.catheter.marker_offsets[1], tissue_axis=axis)


def fresh(tracker):
    try:
        return tracker.latest()
    except DeviceError:
        return None


def test_vision_worker_process_decodes_and_measures_the_frames_itself(rendered_video):
    path, cfg, truths = rendered_video
    with camera_tracker(path, cfg) as tracker:
        assert tracker.camera is None and tracker.worker.backend == "process"
        assert tracker.worker.pid not in (None, os.getpid())
        seen = []
        assert wait_until(lambda: (obs := fresh(tracker)) is not None and (seen.append(obs) or len(seen) >= 40))
        for obs in seen[-10:]:  # each pose is one of the rendered ones, to the vision's accuracy
            err = min(float(np.hypot(*(np.asarray(obs.tip[:2]) - t.tip[:2]))) for t in truths)
            assert err < 0.3e-3
            assert obs.tissue is not None and obs.tissue_reason is None
        assert tracker.processed >= 2 and tracker.last_result.frame.image.size == 0  # no pixels crossed


def test_the_vision_workers_death_latches_a_camera_fault_until_it_is_back(rendered_video):
    from test_slave_fakes import ScriptedActuator
    path, cfg, _ = rendered_video
    tracker = camera_tracker(path, cfg)
    core = SlaveCore(ScriptedActuator(), tracker)
    clock = time.monotonic
    try:
        core.submit_command(Command(CommandKind.ENABLE, 1, 0.0), clock())
        assert wait_until(lambda: core.tick(clock()).tip is not None)
        pid = tracker.worker.pid
        os.kill(pid, signal.SIGKILL)
        assert wait_until(lambda: safety.CAMERA in core.tick(clock()).faults)
        st = core.state
        assert "worker process died" in st.fault_reasons[safety.CAMERA] and st.mode == "hold"
        core.submit_command(Command(CommandKind.RESET, 2, 0.0), clock())
        assert safety.CAMERA in core.faults                     # refused: the worker is gone
        assert any("reset: camera persists" in e.reason for e in core.drain_events())
        # it comes back on its own (a new process, the camera reopened), then reset clears
        assert wait_until(lambda: fresh(tracker) is not None and tracker.worker.pid not in (None, pid))
        assert tracker.worker.restarts == 1
        core.tick(clock())
        core.submit_command(Command(CommandKind.RESET, 3, 0.0), clock())
        assert safety.CAMERA not in core.faults
    finally:
        core.close()
        tracker.close()


def _slave_on_moving_wall():
    from sim.scenarios.setup import build_slave, moving_wall_bench
    world, cfg = moving_wall_bench(freq_hz=0.5, amplitude=0.002, wall_y=0.026)
    base = build_slave(world, cfg, feedback="estimated", verbose=False)
    core = SlaveCore(base.actuator, base.tracker, force_sensor=base.force_sensor, calibration=base.calibration,
                     config=base.config, frame_worker="process")
    return world, core


def _run(world, core, t, ticks, seq=None):
    for k in range(ticks):
        t += 0.002
        world.advance(t)
        if seq is not None:
            seq[0] += 1
            core.submit_target(ServoTarget(Mode.FORCE, 15 * GF, False, seq[0], t), t)
        core.tick(t)
        time.sleep(0.0003)  # the worker process keeps up (no timing is asserted)
    return t


def test_force_estimate_in_a_worker_process_follows_the_true_force_and_its_death_is_latched():
    world, core = _slave_on_moving_wall()
    try:
        assert core.helper_threads == ()  # nothing of it shares this interpreter's lock
        pid = core._worker.pid
        assert pid not in (None, os.getpid())
        core.submit_command(Command(CommandKind.ENABLE, 1, 0.0), 0.0)
        seq = [0]
        t = _run(world, core, 0.0, 2500, seq)  # 5 s on the bench, force mode at 15 gf
        st = core.state
        assert core.force_estimator.last is None     # this process's copy never estimated...
        assert st.contact and st.force_estimate is not None and st.tissue is not None  # ...the worker did
        assert abs(st.force_estimate - world.truth().force_magnitude) < 3 * GF

        os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + 10.0
        while safety.ESTIMATOR not in core.faults and time.monotonic() < deadline:
            t = _run(world, core, t, 10)
        assert safety.ESTIMATOR in core.faults and "lost" in core.state.fault_reasons[safety.ESTIMATOR]
        assert core.state.mode == "hold"
        assert not core._worker.alive                # restarted only RESTART_AFTER_S later
        core.submit_command(Command(CommandKind.RESET, 2, 0.0), t)
        assert safety.ESTIMATOR in core.faults       # refused while it is gone
        deadline = time.monotonic() + 10.0
        while not (core._worker.alive and core._worker.pid != pid) and time.monotonic() < deadline:
            t = _run(world, core, t, 10)
        assert core._worker.alive and core._worker.pid != pid and core._worker.restarts == 1
        core.submit_command(Command(CommandKind.RESET, 3, 0.0), t)
        assert safety.ESTIMATOR not in core.faults
        t = _run(world, core, t, 200)              # the new worker estimates again
        assert core.state.force_estimate_reason != "no estimate yet" and safety.ESTIMATOR not in core.faults
    finally:
        core.close()


def test_an_unanswered_item_is_a_lost_worker_and_exceptions_come_back_as_errors():
    def work(x):
        if x == "hang":
            time.sleep(60)
        if x == "bad":
            raise ValueError("no good")
        return x * 2
    w = LatestWorker(work, "test-worker", backend="process", answer_timeout=0.5, restart_after=0.2)
    try:
        w.submit(21)
        assert wait_until(lambda: w.latest() is not None)
        assert w.latest().value == 42 and w.latest().error is None
        w.submit("bad")
        assert wait_until(lambda: w.latest().count == 2)
        assert isinstance(w.latest().error, ValueError) and "no good" in str(w.latest().error)
        w.submit("hang")
        with pytest.raises(WorkerLost, match="no answer"):
            assert wait_until(lambda: w.latest() is None, timeout=10.0)
        assert not w.alive
        assert wait_until(lambda: _alive_again(w), timeout=10.0) and w.restarts == 1
        w.submit(5)
        assert wait_until(lambda: w.latest() is not None and w.latest().value == 10)
    finally:
        w.close()


def _alive_again(w):
    try:
        w.latest()
    except WorkerLost:
        return False
    return w.alive


def test_a_worker_process_ends_when_the_slave_process_is_killed():
    import subprocess
    import sys
    script = ("import time\n"
              "from slave.worker import LatestWorker\n"
              "w = LatestWorker(abs, 'orphan-test', backend='process')\n"
              "print(w.pid, flush=True)\n"
              "time.sleep(60)\n")
    slave = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        child = int(slave.stdout.readline())
        assert _running(child)
        slave.kill()
        slave.wait()
        assert wait_until(lambda: not _running(child), timeout=10.0)  # it does not linger as an orphan
    finally:
        if slave.poll() is None:
            slave.kill()
            slave.wait()


def _running(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False
