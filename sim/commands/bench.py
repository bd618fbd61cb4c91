"""``catheter-sim bench``: the bench's devices on their real protocols.

Starts a Zaber T-Series stage on the binary protocol (pty, paced at 9600 baud), a Zaber
A/X-Series stage on the ASCII protocol (pty) — both 0.1905 µm per microstep, ≈ 25 mm of
travel, position 0 at the handle's rest — an ATI Net F/T box on RDT (UDP on loopback), the
optical strain sensor's serial ADC (pty, :mod:`sim.emulators.strain_adc`) and, on the simulated
bench, its camera as an MJPEG stream over HTTP on loopback (what ``cv2.VideoCapture(url)``
reads), prints where they are, then serves until SIGINT or SIGTERM. First line of output
(``--json``)::

    {"zaber_binary": "/dev/pts/N", "zaber_ascii": "/dev/pts/M", "netft": "127.0.0.1:PORT",
     "strain_adc": "/dev/pts/K",
     "camera": "http://127.0.0.1:PORT/stream.mjpg", "camera_calibration": {"mm_per_px", "base_px"},
     "camera_latency_s": L,
     "links": {"zaber_binary": PATH, "zaber_ascii": PATH} (with --link-dir)}

The force box and the camera read one simulated bench (``sim.world.World``, ``--force world``,
the default): the handle of the World follows the stage chosen by ``--force-from``, the wrench
is what the World's force sensor measures, the ADC's voltages what its strain sensor reads, and
the frames are rendered from the World (``--tissue-motion``: the tissue beats under the tip)
and served ``camera_latency_s`` after their exposure (the camera's mean delivery delay, as its
datasheet would give it: a client stamps each frame at its arrival minus that).
``--force spring`` replaces the World by a spring wall on that stage's position (``--wall-mm``,
``--wall-stiffness``; no camera) and the voltages by the thesis' eq 4.2 of that position.

``--control`` reads device-loss commands from stdin, one per line, and answers each with one
JSON line on stdout: ``unplug stage`` / ``plug stage`` (both stage ptys closed and re-created
behind their ``--link-dir`` links), ``mute netft`` / ``unmute netft`` (the force box goes
silent), ``stop camera`` / ``start camera`` (the video stream stops). Details about the stages
(microstep sizes, travel) go to stderr.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.cli import print_json
from sim.commands._bench_args import add_bench_arguments, bench_from_args
from sim.emulators.force_source import ForceSource, SpringWall, WorldWrench
from sim.emulators.netft import NetFTConfig, NetFTEmulator
from sim.emulators.pty_port import SerialEmulator
from sim.emulators.stage import T_SERIES_STAGE, StageModel
from sim.emulators.strain_adc import HandleVoltages, StrainAdcDevice, WorldVoltages
from sim.emulators.zaber_ascii import ZaberAsciiDevice
from sim.emulators.zaber_binary import ZaberBinaryDevice

MM = 1e-3
CAMERA_SYNC_LAG_S = 0.02
"""The camera draws the World as the force box keeps it (advanced on every 1 kHz record) and
only advances it itself when it lags by more than this (s), e.g. while the force box is silent:
the 1 kHz stream never waits for the World to catch up a whole frame period."""
MOTIONS = ("fixed", "sinusoid", "cardiac")


def configure(parser: argparse.ArgumentParser) -> None:
    add_bench_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the endpoints as one JSON line")
    parser.add_argument("--force", choices=("world", "spring"), default="world",
                        help="what the force box measures: the simulated bench (default) or a spring wall")
    parser.add_argument("--force-from", choices=("binary", "ascii"), default="binary",
                        help="which stage drives the handle behind the force box (default binary)")
    parser.add_argument("--wall-mm", type=float, default=12.0, help="spring wall position on the stage, mm (default 12)")
    parser.add_argument("--wall-stiffness", type=float, default=20.0, help="spring wall stiffness, N/m (default 20)")
    parser.add_argument("--netft-port", type=int, default=0, help="UDP port of the force box (default: any free one)")
    parser.add_argument("--rdt-rate", type=float, default=1000.0, help="RDT records per second (default 1000)")
    parser.add_argument("--counts-per-force", type=float, default=1e6, help="force box calibration, counts/N")
    parser.add_argument("--counts-per-torque", type=float, default=1e6, help="force box calibration, counts/N·m")
    parser.add_argument("--adc-rate", type=int, default=500, help="strain ADC samples per second at start-up (default 500)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: run until signalled)")
    parser.add_argument("--tissue-motion", choices=MOTIONS, default="fixed",
                        help="tissue motion of the simulated bench (default fixed)")
    parser.add_argument("--tissue-freq-hz", type=float, default=1.0, help="tissue motion frequency, Hz")
    parser.add_argument("--tissue-amplitude-mm", type=float, default=2.0, help="tissue motion amplitude, mm")
    parser.add_argument("--tissue-resp-mm", type=float, default=0.0,
                        help="respiration added to the cardiac motion: half excursion, mm (default 0: none)")
    parser.add_argument("--tissue-resp-hz", type=float, default=0.2, help="breathing rate, Hz (default 0.2)")
    parser.add_argument("--no-camera", action="store_true", help="no camera stream")
    parser.add_argument("--camera-port", type=int, default=0, help="TCP port of the camera stream (default: any free one)")
    parser.add_argument("--link-dir", metavar="DIR", help="stable links DIR/zaber_binary, DIR/zaber_ascii to the stage ptys")
    parser.add_argument("--control", action="store_true", help="read device-loss commands from stdin")


def tissue_motion(kind: str, amplitude_mm: float, freq_hz: float, resp_mm: float = 0.0, resp_hz: float = 0.2):
    """The tissue motion named on the command line (``fixed``, ``sinusoid``, ``cardiac``; a
    cardiac one with ``resp_mm`` > 0 breathes too, at ``resp_hz``)."""
    from sim.tissue import Cardiac, Fixed, RespirationHeartbeat, Sinusoid
    if kind == "fixed":
        return Fixed()
    if kind == "sinusoid":
        return Sinusoid(amplitude_mm * MM, freq_hz)
    if resp_mm > 0:
        return RespirationHeartbeat(heart_amplitude=amplitude_mm * MM, heart_hz=freq_hz,
                                    resp_amplitude=resp_mm * MM, resp_hz=resp_hz)
    return Cardiac(amplitude=amplitude_mm * MM, freq_hz=freq_hz)


def _force_source(args: argparse.Namespace, stage: StageModel) -> tuple[ForceSource, str]:
    if args.force == "spring":
        if not args.wall_stiffness >= 0:
            raise ValueError(f"--wall-stiffness must be >= 0, got {args.wall_stiffness}")
        return (SpringWall(stage, wall_m=args.wall_mm * 1e-3, stiffness=args.wall_stiffness),
                f"spring wall at {args.wall_mm} mm, {args.wall_stiffness} N/m")
    from sim.world import World

    world = World(bench_from_args(args), seed=args.seed,
                  motion=tissue_motion(args.tissue_motion, args.tissue_amplitude_mm, args.tissue_freq_hz,
                                       args.tissue_resp_mm, args.tissue_resp_hz))
    return WorldWrench(world, stage), "sim.world.World force sensor"


def _camera(source: WorldWrench, clock, port: int, seed: int):
    """The World's camera as an MJPEG stream: each frame drawn from a snapshot of the World
    brought to now (the rendering itself runs outside the World's lock)."""
    from sim.emulators.video import MjpegStream
    from sim.render import render_frame
    world = source.world
    cam = world.cfg.camera
    rng = np.random.default_rng([seed, 1])  # the camera's own noise stream, apart from the World's

    def render() -> tuple[np.ndarray, float]:
        with source.lock:
            exposed = clock()
            source.touch(exposed)
            source.sync(exposed, lead=CAMERA_SYNC_LAG_S)
            scene = world.scene()
        return render_frame(**scene, camera=cam, rng=rng)[0], exposed

    return MjpegStream(render, fps=cam.fps, port=port, latency_s=cam.mean_latency)


class _Devices:
    """The served devices, for the ``--control`` commands."""

    def __init__(self) -> None:
        self.stages: list[SerialEmulator] = []
        self.netft: NetFTEmulator | None = None
        self.camera: Any = None

    def apply(self, line: str) -> dict[str, Any]:
        words = line.split()
        if len(words) != 2:
            return {"control": line, "ok": False, "error": "expected '<verb> <device>'"}
        verb, device = words
        if device == "stage" and verb in ("unplug", "plug"):
            for emu in self.stages:
                (emu.unplug if verb == "unplug" else emu.plug)()
        elif device == "netft" and verb in ("mute", "unmute") and self.netft is not None:
            self.netft.mute(verb == "mute")
        elif device == "camera" and verb in ("stop", "start") and self.camera is not None:
            (self.camera.pause if verb == "stop" else self.camera.resume)()
        else:
            return {"control": line, "ok": False, "error": f"unknown command {line!r}"}
        return {"control": line, "ok": True, "t": time.monotonic()}


def _control_loop(devices: _Devices, stop: threading.Event) -> None:
    for line in sys.stdin:
        if stop.is_set():
            return
        line = line.strip()
        if line:
            print(json.dumps(devices.apply(line)), flush=True)


def run(args: argparse.Namespace) -> int:
    sys.setswitchinterval(1e-4)  # the 1 kHz force stream must get the GIL quickly from the render thread
    if not 0 <= args.netft_port < 65536:
        raise ValueError(f"--netft-port must be 0..65535, got {args.netft_port}")
    if not 0 <= args.camera_port < 65536:
        raise ValueError(f"--camera-port must be 0..65535, got {args.camera_port}")
    if not 1 <= args.adc_rate <= 2000:
        raise ValueError(f"--adc-rate must be 1..2000, got {args.adc_rate}")
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0, got {args.duration}")
    if not (args.tissue_freq_hz > 0 and args.tissue_amplitude_mm >= 0):
        raise ValueError("--tissue-freq-hz must be > 0 and --tissue-amplitude-mm >= 0")
    if not (math.isfinite(args.tissue_resp_mm) and args.tissue_resp_mm >= 0):
        raise ValueError(f"--tissue-resp-mm must be >= 0, got {args.tissue_resp_mm}")
    links = Path(args.link_dir) if args.link_dir else None
    if links is not None and not links.is_dir():
        raise ValueError(f"--link-dir: no such directory {args.link_dir!r}")
    netft_config = NetFTConfig(counts_per_force=args.counts_per_force, counts_per_torque=args.counts_per_torque,
                               rate_hz=args.rdt_rate)
    clock = time.monotonic
    binary_stage = StageModel(T_SERIES_STAGE, clock())
    ascii_stage = StageModel(T_SERIES_STAGE, clock())
    source, source_text = _force_source(args, binary_stage if args.force_from == "binary" else ascii_stage)

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    opened: list[Any] = []
    devices = _Devices()
    try:
        binary = SerialEmulator(ZaberBinaryDevice(binary_stage), baud=9600,
                                link=links / "zaber_binary" if links else None)
        opened.append(binary)
        ascii_ = SerialEmulator(ZaberAsciiDevice(ascii_stage), baud=None, link=links / "zaber_ascii" if links else None)
        opened.append(ascii_)
        devices.stages = [binary, ascii_]
        netft = NetFTEmulator(source, port=args.netft_port, config=netft_config)
        opened.append(netft)
        devices.netft = netft
        stage = binary_stage if args.force_from == "binary" else ascii_stage
        volts = WorldVoltages(source) if isinstance(source, WorldWrench) else HandleVoltages(stage)
        adc = SerialEmulator(StrainAdcDevice(volts, rate_hz=args.adc_rate), baud=None)
        opened.append(adc)
        if isinstance(source, WorldWrench):
            source.follow(clock, period_s=2e-3)  # the physics keeps time on its own thread, not on the force stream's
            opened.append(source)
        endpoints: dict[str, Any] = {"zaber_binary": binary.path, "zaber_ascii": ascii_.path, "netft": netft.endpoint,
                                     "strain_adc": adc.path}
        if isinstance(source, WorldWrench) and not args.no_camera:
            devices.camera = _camera(source, clock, args.camera_port, args.seed)
            opened.append(devices.camera)
            endpoints["camera"] = devices.camera.url
            endpoints["camera_calibration"] = source.world.camera_calibration
            endpoints["camera_latency_s"] = devices.camera.latency_s
        if links is not None:
            endpoints["links"] = {"zaber_binary": binary.link, "zaber_ascii": ascii_.link}
        if args.json:
            print_json(endpoints)
        else:
            for name, where in endpoints.items():
                print(f"{name:13s} {where}", flush=True)
        print(f"bench: both stages {T_SERIES_STAGE.microstep_m * 1e6:.6g} µm/microstep, travel "
              f"{T_SERIES_STAGE.max_position} microsteps (binary paced at 9600 baud); "
              f"force box: {source_text} behind the {args.force_from} stage, "
              f"{args.counts_per_force:g} counts/N; serving until SIGINT/SIGTERM", file=sys.stderr, flush=True)
        if args.control:
            threading.Thread(target=_control_loop, args=(devices, stop), name="bench-control", daemon=True).start()
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            stop.wait(0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic())))
    finally:
        for device in reversed(opened):
            device.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print("bench: stopped", file=sys.stderr, flush=True)
    return 0
