"""The demo's contact and compensation windows, in process and faster than real time: a quick
stand-in for ``catheter-sim demo --json`` when bisecting the controller.

The demo's session script (``master/sessions/demo.toml``) up to its baseline step drives the
simulated slave ``catheter-slave run --sim`` builds (same bench, tissue, calibration and
default configuration), stepped by ``sim.scenarios.runner.ClosedLoop`` instead of over Zenoh.
Each window's force RMS error is the demo report's (``master.report``: from the step's start
+ ``SETTLE_S`` to the next step, the bench sensor's force against the setpoint), per seed, with
``ratio`` = compensation / contact. The real demo adds the transport and its timing on a shared
machine, so its figures scatter more; this one is deterministic per seed.

    python bench/demo_windows.py [--json] [--seeds 0 1 2 3] [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import json
import math
import tomllib
from importlib import resources

import _bench
import numpy as np

from master.report import SETTLE_S
from shared.contract.targets import CommandKind, Mode
from shared.units import GF, MM
from sim.config import bench_path
from sim.scenarios.runner import ClosedLoop
from sim.scenarios.setup import calibration_for
from slave.commands.run import build_sim
from slave.config import SlaveConfig, with_overrides
from slave.core import SlaveCore

WINDOWS = ("contact", "compensation")
LAST_STEP = "baseline approach"
"""The script runs up to this step: the fixed-handle baseline after it needs no slave control."""


def _value(v: str):
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def run_seed(seed: int, overrides: dict, steps: list[dict], setpoint: float) -> dict:
    args = argparse.Namespace(bench_config=str(bench_path("default")), bench_set=[], tissue_motion="cardiac",
                              tissue_amplitude_mm=5.0, tissue_freq_hz=1.2, tissue_resp_mm=2.0, tissue_resp_hz=0.2,
                              seed=seed)
    world, actuator, tracker, sensor, scene, calib_bench = build_sim(args)
    nx, ny = scene["tissue"]["normal"]
    cfg = with_overrides(SlaveConfig(), {"estimation.contact_direction": math.atan2(ny, nx), **overrides})
    sensor.bias()
    core = SlaveCore(actuator, tracker, force_sensor=sensor, calibration=calibration_for(calib_bench), config=cfg)
    loop = ClosedLoop(world, core)
    handle = 0.0
    for st, nxt in zip(steps, steps[1:]):
        if st.get("command") == "enable":
            loop.command(CommandKind.ENABLE)
        span = nxt["at"] - st["at"]
        mode = st.get("mode")
        if mode == "handle":
            h0, h1, t0, ramp = handle, st["value_mm"] * MM, loop.t, float(st.get("ramp_s", 0.0))
            loop.run(span, lambda t: (Mode.HANDLE, h1 if ramp <= 0 else h0 + (h1 - h0) * min(1.0, (t - t0) / ramp), False))
            handle = h1
        elif mode == "force":
            comp = bool(st.get("motion_compensation", False))
            loop.run(span, lambda t: (Mode.FORCE, st["value_gf"] * GF, comp))
        else:
            loop.run(span, lambda t: (Mode.HOLD, 0.0, False))
    rec = loop.record()
    t, force = rec["t"], rec["force"]
    out = {}
    for st, nxt in zip(steps, steps[1:]):
        if st.get("label") in WINDOWS:
            m = (t >= st["at"] + SETTLE_S) & (t < nxt["at"])
            out[st["label"]] = float(np.sqrt(np.mean((force[m] - setpoint) ** 2)) / GF)
    out["ratio"] = out["compensation"] / out["contact"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="slave configuration override")
    args = ap.parse_args()
    overrides = {k: _value(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    doc = tomllib.loads((resources.files("master") / "sessions" / "demo.toml").read_text())
    steps = doc["step"]
    last = next(i for i, st in enumerate(steps) if st.get("label") == LAST_STEP)
    steps = steps[:last + 1]
    rows = {f"seed{s}": run_seed(s, overrides, steps, doc["setpoint_gf"] * GF) for s in args.seeds}
    ratios = [r["ratio"] for r in rows.values()]
    _bench.emit({**rows, "ratio_mean": float(np.mean(ratios)), "ratio_max": float(np.max(ratios))}, args.json)


if __name__ == "__main__":
    main()
