"""Wire traffic and data freshness of the hardware drivers against the device emulators.

    python bench/drivers.py --json [--seconds S]

For each Zaber protocol a 500 Hz loop streams a sinusoidal handle target (10 ± 3 mm,
0.5 Hz) into the driver, which talks to the emulator over a real pty (the binary line
paced at 9600 baud as on hardware). Reported per protocol: command() calls/s, moves and
polls put on the wire per second, bytes/s sent and the share of the line that is
(``line_use``, both directions estimated), the age of the newest position (p50/p99, ms)
and the RMS of stage position minus target (mm; includes the stage's own speed limit).
For the Net F/T driver at 1 kHz RDT over loopback: records/s, lost records and the age of
the newest sample (p50/p99, ms). Medians of a shared machine: compare within one run.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import _bench  # first: import path (bench/sim.py must not shadow the sim package)
import numpy as np

from sim.emulators.force_source import ConstantWrench
from sim.emulators.netft import NetFTConfig as EmulatorConfig
from sim.emulators.netft import NetFTEmulator
from sim.emulators.pty_port import SerialEmulator
from sim.emulators.stage import T_SERIES_STAGE, X_SERIES_STAGE, StageModel
from sim.emulators.zaber_ascii import ZaberAsciiDevice
from sim.emulators.zaber_binary import ZaberBinaryDevice
from slave.drivers.netft import NetFTConfig, NetFTSensor
from slave.drivers.stage import StageConfig
from slave.drivers.zaber_ascii import ZaberAsciiStage
from slave.drivers.zaber_binary import ZaberBinaryStage

LOOP_HZ = 500.0


def stage_run(protocol: str, seconds: float) -> dict:
    if protocol == "binary":
        spec, device_cls, driver_cls, baud, command_hz = T_SERIES_STAGE, ZaberBinaryDevice, ZaberBinaryStage, 9600, 25.0
    else:
        spec, device_cls, driver_cls, baud, command_hz = X_SERIES_STAGE, ZaberAsciiDevice, ZaberAsciiStage, 115200, 50.0
    device = device_cls(StageModel(spec, time.monotonic()))
    emulator = SerialEmulator(device, baud=baud)
    driver = driver_cls(StageConfig(port=emulator.path, microstep_m=spec.microstep_m, baud=baud, command_hz=command_hz))
    try:
        driver.command(0.010, 0.02)
        time.sleep(0.8)  # reach the centre first
        moves0, polls0, bytes0 = driver.moves_sent, driver.polls_sent, driver.bytes_sent
        ages, errors, calls = [], [], 0
        t0 = time.monotonic()
        next_t = t0
        while (now := time.monotonic()) - t0 < seconds:
            target = 0.010 + 0.003 * math.sin(2 * math.pi * 0.5 * (now - t0))
            driver.command(target, 0.02)
            state = driver.read()
            ages.append(now - state.stamp)
            errors.append(device.stage.position_m - target)
            calls += 1
            next_t += 1.0 / LOOP_HZ
            time.sleep(max(0.0, next_t - time.monotonic()))
        elapsed = time.monotonic() - t0
        sent = driver.bytes_sent - bytes0
        polls = driver.polls_sent - polls0
        moves = driver.moves_sent - moves0
        # replies: binary answers each poll (6 bytes; a streamed move is pre-empted before it
        # finishes, so it seldom replies); ASCII answers every command (~26 bytes)
        reply_bytes = polls * 6 if protocol == "binary" else (polls + moves) * 26
        return {
            "baud": baud,
            "command_calls_per_s": calls / elapsed,
            "moves_per_s": moves / elapsed,
            "polls_per_s": polls / elapsed,
            "bytes_sent_per_s": sent / elapsed,
            "line_use": max(sent, reply_bytes) / elapsed * 10.0 / baud,
            "position_age_p50_ms": float(np.percentile(ages, 50) * 1e3),
            "position_age_p99_ms": float(np.percentile(ages, 99) * 1e3),
            "tracking_rms_mm": float(np.sqrt(np.mean(np.square(errors))) * 1e3),
        }
    finally:
        driver.close()
        emulator.close()


def netft_run(seconds: float) -> dict:
    with NetFTEmulator(ConstantWrench((0.1, -0.2, 0.0, 0.0, 0.0, 0.0)), config=EmulatorConfig(rate_hz=1000.0)) as emu, \
            NetFTSensor(NetFTConfig(host="127.0.0.1", port=emu.address[1], stale_after=0.1)) as sensor:
        records0 = sensor.records
        ages = []
        t0 = time.monotonic()
        next_t = t0
        while (now := time.monotonic()) - t0 < seconds:
            ages.append(now - sensor.read().stamp)
            next_t += 1.0 / LOOP_HZ
            time.sleep(max(0.0, next_t - time.monotonic()))
        elapsed = time.monotonic() - t0
        return {
            "records_per_s": (sensor.records - records0) / elapsed,
            "lost": sensor.lost,
            "sample_age_p50_ms": float(np.percentile(ages, 50) * 1e3),
            "sample_age_p99_ms": float(np.percentile(ages, 99) * 1e3),
        }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="streaming time per device, s (default 4)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if not args.seconds > 0:
        print("error: --seconds must be > 0", file=sys.stderr)
        return 2
    result = {"zaber_binary": stage_run("binary", args.seconds), "zaber_ascii": stage_run("ascii", args.seconds),
              "netft": netft_run(args.seconds)}
    _bench.emit(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
