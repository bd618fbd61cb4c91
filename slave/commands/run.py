"""``catheter-slave [run]``: the slave process, on hardware or (``--sim``) on the simulated bench.

The composition root: it builds the devices (the simulator's in-process twins with ``--sim``,
else the drivers of ``slave.drivers`` from the device options), the core, the Zenoh session
and endpoint, then runs ``endpoint.tick`` in a fixed-rate loop until SIGINT/SIGTERM or
``--duration``. With ``--sim`` the simulated bench is advanced to the loop's clock before each
tick, so it runs in real time. The first line on stdout is a JSON object saying where the slave
listens (``{"ready": true, "id": ..., "listen": [...]}``).

``--record DIR`` keeps the slave's black box (:mod:`slave.blackbox`) in ``DIR``;
``--clock-offset-s X`` runs the slave on a wall clock X s off (tests of the clock-offset exchange).
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time

from shared.cli import UsageError
from shared.contract.keys import Keys
from shared.contract.exposure import LOOPBACK_DEFAULT_LISTEN, default_listen, refuse_or_warn
from shared.contract.transport import add_transport_args, open_session, options_from_args

MM = 1e-3


def configure(p: argparse.ArgumentParser) -> None:
    add_transport_args(p)
    p.add_argument("--sim", action="store_true", help="run on the in-process simulated bench")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--slave-config", metavar="FILE", help="SlaveConfig JSON (slave.config.SlaveConfig.to_dict form)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="SlaveConfig override, dotted key (limits.watchdog_timeout=0.1); repeatable")
    p.add_argument("--calibration", default="auto", metavar="FILE|auto|none",
                   help="calibration file (catheter-slave calibrate); 'auto' = with --sim, the simulated "
                        "bench's own: a session recorded on it and fitted (cached)")
    p.add_argument("--max-age", type=float, help="reject targets older than this, s (default: watchdog timeout)")
    p.add_argument("--insecure", action="store_true",
                   help="run even when listening on / connecting to a non-loopback endpoint without mutual TLS "
                        "or user/password (says so on stderr and in a slave/event)")
    p.add_argument("--stats", action="store_true", help="print loop statistics as JSON on exit")
    p.add_argument("--record", metavar="DIR", help="black box: write the slave's own MCAP log into DIR "
                                                   "(inputs with verdicts, states, events, calibration)")
    p.add_argument("--record-decimate", type=int, default=1, metavar="N",
                   help="black box: keep every N-th state (default 1: loop rate)")
    p.add_argument("--lease-ttl", type=float, default=1.0, metavar="S",
                   help="a commanding master's lease lasts this long without renewal, s")
    p.add_argument("--clock-offset-s", type=float, default=0.0, metavar="X",
                   help="test option: run on a wall clock X s ahead (negative: behind)")
    p.add_argument("--spin-us", type=float, default=100.0, help="busy-wait this long before each tick, µs")
    p.add_argument("--realtime", action="store_true",
                   help="run the control thread under SCHED_FIFO with memory locked (mlockall), where the "
                        "system allows it; a clear message on stderr where it does not")
    p.add_argument("--rt-priority", type=int, default=80, help="SCHED_FIFO priority with --realtime (1-99, default 80)")
    g = p.add_argument_group("simulated bench (--sim)")
    g.add_argument("--bench-config", metavar="FILE", help="sim bench configuration JSON")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--bench-set", action="append", default=[], metavar="KEY=VALUE",
                   help="bench override, dotted key (tissue.stiffness=120, tissue.point=[0.065,0.032]); repeatable")
    g.add_argument("--tissue-motion", default="cardiac",
                   choices=("fixed", "sinusoid", "cardiac"), help="tissue motion of the simulated heart")
    g.add_argument("--tissue-freq-hz", type=float, default=1.0)
    g.add_argument("--tissue-amplitude-mm", type=float, default=2.0)
    g.add_argument("--tissue-resp-mm", type=float, default=0.0,
                   help="respiration added to the cardiac motion: half excursion, mm (0: none)")
    g.add_argument("--tissue-resp-hz", type=float, default=0.2, help="breathing rate, Hz")
    h = p.add_argument_group("hardware")
    h.add_argument("--zaber-binary", metavar="PORT", help="Zaber stage, binary protocol, on this serial port")
    h.add_argument("--zaber-ascii", metavar="PORT", help="Zaber stage, ASCII protocol, on this serial port")
    h.add_argument("--microstep-um", type=float, default=0.1905, help="stage travel per microstep, µm")
    h.add_argument("--stage-poll-hz", type=float, default=20.0, help="stage position polls per second")
    h.add_argument("--stage-timeout-s", type=float, default=0.5,
                   help="a stage reply slower than this (or no position for this long) is a lost stage, s")
    h.add_argument("--netft", metavar="HOST:PORT", help="ATI Net F/T sensor (RDT over UDP)")
    h.add_argument("--camera", metavar="INDEX|URL|FILE", help="camera for tip tracking")
    h.add_argument("--mm-per-px", type=float, help="camera scale, mm per pixel")
    h.add_argument("--base-px", type=float, nargs=2, metavar=("U", "V"), help="base point pixel")
    h.add_argument("--camera-latency-s", type=float, default=0.0,
                   help="the camera's exposure-to-delivery delay, s: frames are stamped at their arrival minus it "
                        "(default %(default)s)")
    h.add_argument("--tip-offset-mm", type=float, default=0.0,
                   help="distal tip marker to the distal end of the rigid tip, mm (the catheter's geometry)")
    h.add_argument("--centerline", action="store_true", help="extract the catheter's centerline from every frame "
                                                             "(published on slave/shape)")


def _overrides(items: list[str], flag: str) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"{flag}: expected KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def _slave_config(args, defaults: dict | None = None):
    """SlaveConfig: ``defaults`` (dotted keys), then the ``--slave-config`` file, then ``--set``."""
    from slave.config import SlaveConfig, with_overrides
    cfg = with_overrides(SlaveConfig(), defaults) if defaults else SlaveConfig()
    if args.slave_config:
        with open(args.slave_config) as f:
            cfg = SlaveConfig.from_dict(json.load(f))
    overrides = _overrides(args.set, "--set")
    return with_overrides(cfg, overrides) if overrides else cfg


def _load_calibration(spec: str, bench_cfg=None):
    """The calibration from ``--calibration``: ``none`` (None); ``auto`` = the simulated bench
    ``bench_cfg``'s own (a calibration session recorded on it and fitted by ``catheter-slave
    calibrate``'s code, cached; the file the scenarios use); else a calibration file (what
    ``catheter-sim demo --hardware`` hands the slave too). The slave is built from it alone; the
    one place where its calibration is chosen."""
    if spec == "none":
        return None
    if spec == "auto":
        if bench_cfg is None:
            return None
        from sim.scenarios.setup import calibration_for
        return calibration_for(bench_cfg, verbose=True)
    from shared.calibration import load_calibration
    try:
        return load_calibration(spec)
    except OSError as exc:
        raise UsageError(f"--calibration {spec}: {exc.strerror}") from None


def build_sim(args):
    """Simulated bench devices: (world, actuator, tracker, force_sensor, scene, bench config to calibrate on)."""
    from sim.commands.bench import tissue_motion
    from sim.config import load_bench_config, with_overrides
    from sim.world import World
    base = load_bench_config(args.bench_config)
    overrides = _overrides(args.bench_set, "--bench-set")
    bench = with_overrides(base, overrides) if overrides else base
    # the calibration is the catheter's: moving the tissue does not call for a new one
    catheter_only = {k: v for k, v in overrides.items() if not k.startswith("tissue.")}
    calib_bench = with_overrides(base, catheter_only) if catheter_only else base
    motion = tissue_motion(args.tissue_motion, args.tissue_amplitude_mm, args.tissue_freq_hz,
                           args.tissue_resp_mm, args.tissue_resp_hz)
    world = World(bench, seed=args.seed, motion=motion)
    point, normal = world.tissue_surface()
    scene = {"tip_length": bench.catheter.tip_length,
             "tissue": {"point": [float(v) for v in point], "normal": [float(v) for v in normal]}}
    return world, world.actuator, world.tracker, world.force_sensor, scene, calib_bench


def build_hardware(args, cfg):
    """Drivers from the device options: (actuator, tracker, force_sensor). The camera's tissue
    axis is the contact direction of the slave's configuration ``cfg``."""
    limits = cfg.limits
    from slave.drivers.stage import StageConfig
    latency = args.camera_latency_s
    if not (math.isfinite(latency) and 0.0 <= latency < limits.camera_timeout):  # before any device opens
        raise UsageError(f"--camera-latency-s: expected 0 <= L < the camera timeout ({limits.camera_timeout:g} s; "
                         f"a frame that old on arrival is already stale), got {latency!r}")
    if bool(args.zaber_binary) == bool(args.zaber_ascii):
        raise UsageError("hardware: give exactly one of --zaber-binary PORT / --zaber-ascii PORT (or --sim)")
    scfg = StageConfig(port=args.zaber_binary or args.zaber_ascii, microstep_m=args.microstep_um * 1e-6,
                       handle_min=limits.handle_min, handle_max=limits.handle_max, max_speed=limits.speed_max,
                       poll_hz=args.stage_poll_hz, timeout=args.stage_timeout_s)
    if args.zaber_binary:
        from slave.drivers.zaber_binary import ZaberBinaryStage
        actuator = ZaberBinaryStage(scfg)
    else:
        from slave.drivers.zaber_ascii import ZaberAsciiStage
        actuator = ZaberAsciiStage(scfg)
    sensor = None
    if args.netft:
        from slave.drivers.netft import NetFTConfig, NetFTSensor
        host, _, port = args.netft.rpartition(":")
        if not host or not port.isdigit():
            raise UsageError(f"--netft: expected HOST:PORT, got {args.netft!r}")
        # the driver's own staleness limit is the slave's force-sensor timeout
        sensor = NetFTSensor(NetFTConfig(host=host, port=int(port), stale_after=limits.force_sensor_timeout))
    tracker = None
    if args.camera is not None:
        if args.mm_per_px is None or args.base_px is None:
            raise UsageError("--camera needs --mm-per-px and --base-px")
        from slave.drivers.camera import CameraTipTracker, CaptureConfig
        source: int | str = int(args.camera) if args.camera.isdigit() else args.camera
        # the camera is opened, decoded and measured in the vision worker process
        capture = CaptureConfig(source=source, stale_after=limits.camera_timeout, latency=latency)
        tracker = CameraTipTracker(capture,
                                   args.mm_per_px, tuple(args.base_px),
                                   tip_offset=args.tip_offset_mm * MM,
                                   tissue_axis=cfg.estimation.contact_direction, centerline=args.centerline)
    return actuator, tracker, sensor


def run(args) -> int:
    if not 1 <= args.rt_priority <= 99:
        raise UsageError(f"--rt-priority: expected 1-99, got {args.rt_priority}")
    from slave.core import SlaveCore
    from slave.endpoint import SlaveEndpoint
    from slave.loop import RateLoop
    from shared.contract.validation import InboundValidator
    from slave.lease import Lease

    sys.setswitchinterval(1e-4)  # Zenoh callback threads must get the GIL quickly from the spinning loop thread
    keys = Keys(args.id)
    if not math.isfinite(args.clock_offset_s):
        raise UsageError("--clock-offset-s: must be a finite number of seconds")
    if not (math.isfinite(args.lease_ttl) and args.lease_ttl > 0):
        raise UsageError("--lease-ttl: must be > 0 s")
    if args.record_decimate < 1:
        raise UsageError("--record-decimate: must be >= 1")
    skew = float(args.clock_offset_s)

    def wall_clock() -> float:
        return time.time() + skew
    topts = default_listen(options_from_args(args), LOOPBACK_DEFAULT_LISTEN)
    insecure = refuse_or_warn(topts, args.insecure, "catheter-slave")  # before any device moves
    cfg = _slave_config(args)
    world = None
    scene = None
    # the session first: opening it stalls the process for a moment, which streaming devices
    # opened before it would see as a lost device
    session = open_session(topts)
    if args.sim:
        world, actuator, tracker, sensor, scene, calib_bench = build_sim(args)
        calibration = _load_calibration(args.calibration, calib_bench)
        # the set-up geometry, as the operator knows it: the force acts along the wall's normal
        nx, ny = scene["tissue"]["normal"]
        cfg = _slave_config(args, {"estimation.contact_direction": math.atan2(ny, nx)})
    else:
        calibration = _load_calibration(args.calibration if args.calibration != "auto" else "none")
        from shared.devices import DeviceError
        try:
            actuator, tracker, sensor = build_hardware(args, cfg)
        except DeviceError as exc:
            raise UsageError(f"hardware: {exc}") from None
    if sensor is not None:
        sensor.bias()  # zero the force sensor with the catheter unloaded, before anything moves
    # the per-frame estimate in a worker process: it shares no interpreter lock with the loop
    core = SlaveCore(actuator, tracker, force_sensor=sensor, calibration=calibration, config=cfg,
                     frame_worker="process")
    blackbox = None
    if args.record:
        from slave.blackbox import BlackBox
        from slave.endpoint import calibration_body
        try:
            blackbox = BlackBox(args.record, keys, decimate=args.record_decimate, clock=wall_clock)
        except OSError as exc:
            raise UsageError(f"--record: cannot write in {args.record!r} ({exc.strerror})") from None
        blackbox.config(cfg.to_dict(), calibration_body(calibration), {
            "id": args.id, "sim": bool(args.sim), "argv": " ".join(sys.argv[1:]),
            "insecure": bool(args.insecure), "insecure_reasons": list(insecure), "clock_offset_s": skew,
            "mode": topts.mode, "listen": list(topts.listen), "connect": list(topts.connect),
            "tls": topts.tls is not None, "user": topts.user, "acl": getattr(topts, "acl", None) is not None})
        print(f"black box: {blackbox.path}", file=sys.stderr, flush=True)
    validator = InboundValidator(max_age=args.max_age or cfg.limits.watchdog_timeout, clock=wall_clock)
    endpoint = SlaveEndpoint(session, core, keys, validator=validator, scene=scene, wall_clock=wall_clock,
                             lease=Lease(args.lease_ttl), recorder=blackbox)
    for reason in insecure:
        endpoint.add_notice({"kind": "insecure", "reason": reason})

    t0 = time.monotonic()
    if world is not None:
        def tick(now: float):
            world.advance(now - t0)
            return endpoint.tick(now - t0)
        endpoint.clock = lambda: time.monotonic() - t0
    else:
        tick = endpoint.tick
    # spin only briefly before each deadline: a spinning loop thread holds the GIL that Zenoh's
    # callbacks need to hand over incoming targets (latency), and time.sleep is precise enough
    loop = RateLoop(cfg.rate_hz, tick, spin=args.spin_us * 1e-6)

    stats_stop = threading.Event()

    def _refresh_stats():  # off the loop thread: percentiles are not the loop's work
        while not stats_stop.wait(1.0):
            endpoint.loop_stats = loop.recent_stats()
    # started before the switch to SCHED_FIFO: a thread inherits its creator's policy
    threading.Thread(target=_refresh_stats, name="loop-stats", daemon=True).start()
    rt = None
    if args.realtime:
        from slave.realtime import lock_holders, make_realtime
        rt = make_realtime(args.rt_priority, helpers=lock_holders())  # drivers' threads included
        for problem in rt.problems:
            print(f"catheter-slave: --realtime: {problem}; continuing without it", file=sys.stderr, flush=True)

    def _stop(*_):
        loop.stop()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)
        signal.signal(signal.SIGINT, _stop)
    print(json.dumps({"ready": True, "id": args.id, "listen": list(topts.listen), "sim": bool(args.sim),
                      "zid": str(session.zid()), "record": str(blackbox.path) if blackbox else None,
                      "realtime": rt.to_dict() if rt is not None else None}), flush=True)
    try:
        stats = loop.run(duration=args.duration)
    finally:
        stats_stop.set()
        endpoint.close()
        session.close()
        core.close()
        if blackbox is not None:
            blackbox.close({"clean_exit": "true"})
        for dev in (actuator, tracker, sensor):
            if dev is not None and hasattr(dev, "close"):
                try:
                    dev.close()
                except Exception:
                    pass
    if args.stats:
        print(json.dumps({"loop": stats.to_dict(), "realtime": rt.to_dict() if rt is not None else None,
                          "rejected": endpoint.inputs_rejected,
                          "servo_received": endpoint.servo_received}), flush=True)
    return 0
