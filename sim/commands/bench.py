"""``catheter-sim bench``: the bench's devices on their real protocols.

Starts a Zaber T-Series stage on the binary protocol (pty, paced at 9600 baud), a Zaber
A/X-Series stage on the ASCII protocol (pty) — both 0.1905 µm per microstep, ≈ 25 mm of
travel, position 0 at the handle's rest — an ATI Net F/T box on RDT (UDP on loopback) and the
optical strain sensor's serial ADC (pty, :mod:`sim.emulators.strain_adc`), prints where they
are, then serves until SIGINT or SIGTERM. First line of output (``--json``)::

    {"zaber_binary": "/dev/pts/N", "zaber_ascii": "/dev/pts/M", "netft": "127.0.0.1:PORT",
     "strain_adc": "/dev/pts/K"}

The force box reads the simulated bench (``sim.world.World``, ``--force world``, the
default): the handle of the World follows the stage chosen by ``--force-from`` and the
wrench is what the World's force sensor measures, the ADC's voltages what its strain sensor
reads. ``--force spring`` replaces the World by a spring wall on that stage's position
(``--wall-mm``, ``--wall-stiffness``) and the voltages by the thesis' eq 4.2 of that position.
Details about the stages (microstep sizes, travel) go to stderr.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from typing import Any

from shared.cli import print_json
from sim.commands._bench_args import add_bench_arguments, bench_from_args
from sim.emulators.force_source import ForceSource, SpringWall, WorldWrench
from sim.emulators.netft import NetFTConfig, NetFTEmulator
from sim.emulators.pty_port import SerialEmulator
from sim.emulators.stage import T_SERIES_STAGE, StageModel
from sim.emulators.strain_adc import HandleVoltages, StrainAdcDevice, WorldVoltages
from sim.emulators.zaber_ascii import ZaberAsciiDevice
from sim.emulators.zaber_binary import ZaberBinaryDevice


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


def _force_source(args: argparse.Namespace, stage: StageModel) -> tuple[ForceSource, str]:
    if args.force == "spring":
        if not args.wall_stiffness >= 0:
            raise ValueError(f"--wall-stiffness must be >= 0, got {args.wall_stiffness}")
        return (SpringWall(stage, wall_m=args.wall_mm * 1e-3, stiffness=args.wall_stiffness),
                f"spring wall at {args.wall_mm} mm, {args.wall_stiffness} N/m")
    from sim.world import World

    world = World(bench_from_args(args), seed=args.seed)
    return WorldWrench(world, stage, max_speed=world.cfg.actuation.max_speed), "sim.world.World force sensor"


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.netft_port < 65536:
        raise ValueError(f"--netft-port must be 0..65535, got {args.netft_port}")
    if not 1 <= args.adc_rate <= 2000:
        raise ValueError(f"--adc-rate must be 1..2000, got {args.adc_rate}")
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0, got {args.duration}")
    netft_config = NetFTConfig(counts_per_force=args.counts_per_force, counts_per_torque=args.counts_per_torque,
                               rate_hz=args.rdt_rate)
    clock = time.monotonic
    binary_stage = StageModel(T_SERIES_STAGE, clock())
    ascii_stage = StageModel(T_SERIES_STAGE, clock())
    source, source_text = _force_source(args, binary_stage if args.force_from == "binary" else ascii_stage)

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    opened: list[Any] = []
    try:
        binary = SerialEmulator(ZaberBinaryDevice(binary_stage), baud=9600)
        opened.append(binary)
        ascii_ = SerialEmulator(ZaberAsciiDevice(ascii_stage), baud=None)
        opened.append(ascii_)
        netft = NetFTEmulator(source, port=args.netft_port, config=netft_config)
        opened.append(netft)
        stage = binary_stage if args.force_from == "binary" else ascii_stage
        volts = WorldVoltages(source) if args.force == "world" else HandleVoltages(stage)
        adc = SerialEmulator(StrainAdcDevice(volts, rate_hz=args.adc_rate), baud=None)
        opened.append(adc)
        endpoints = {"zaber_binary": binary.path, "zaber_ascii": ascii_.path, "netft": netft.endpoint,
                     "strain_adc": adc.path}
        if args.json:
            print_json(endpoints)
        else:
            for name, where in endpoints.items():
                print(f"{name:13s} {where}", flush=True)
        print(f"bench: both stages {T_SERIES_STAGE.microstep_m * 1e6:.6g} µm/microstep, travel "
              f"{T_SERIES_STAGE.max_position} microsteps (binary paced at 9600 baud); "
              f"force box: {source_text} behind the {args.force_from} stage, "
              f"{args.counts_per_force:g} counts/N; serving until SIGINT/SIGTERM", file=sys.stderr, flush=True)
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
