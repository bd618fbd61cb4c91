"""The slave's black box: what it costs the loop thread and how much disk it takes.

Feeds a :class:`slave.blackbox.BlackBox` what a 500 Hz slave gives it each tick (one
``slave/measured`` as the slave publishes it, one ``master/servo`` input with its verdict), in
real time, and reports the loop thread's cost per tick, the file's growth per second of
session, and how much of the session a SIGKILL at the end would lose (the part after the last
flush). ``yield_*`` time a bare ``sleep(0)`` in the same loop: what the machine and the GIL
add to any call there, for comparison. Prints one JSON object:

    {"rate_hz", "duration_s", "ticks", "call_p50_us", "call_p99_us", "yield_p50_us", "yield_p99_us", "bytes_per_s",
     "unflushed_s", "states_read", "inputs_read"}

Run: ``python bench/blackbox.py --json [--duration 10] [--rate 500] [--decimate 1]``.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import time

import _bench  # noqa: F401  (import path)
import numpy as np

from shared.contract.keys import Keys
from shared.contract.messages import encode
from slave.blackbox import BlackBox, read_blackbox

MEASURED = {"operating_state": "ENABLED", "is_homed": True, "is_busy": False, "mode": "force", "enabled": True,
            "motion_compensation": True, "handle": 0.0123, "handle_setpoint": 0.01231,
            "tip": [0.0712, 0.0281, 0.7431], "free_tip_angle": 0.81, "force_estimate": 0.196,
            "force_estimate_valid": True, "force_measured": 0.2001, "band": "safe", "contact": True, "faults": [],
            "rejected": 0, "tissue_position": 0.0011, "tissue_frequency": 1.02, "tissue_phase": 2.1,
            "loop_period": 0.002, "loop_overruns": 0, "servo_seq": 1, "servo_dwell": 0.0011, "tip_age": 0.05,
            "servo_received": 1, "master_alive": True, "lease_holder": "op@host pid 1", "clock_offset": 0.0002,
            "clock_rtt": 0.0004}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--decimate", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if not (args.duration > 0 and args.rate > 0 and args.decimate >= 1):
        print("error: --duration and --rate must be positive, --decimate >= 1", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as d:
        # the writer runs in a child that is SIGKILLed at the end, as a slave would be
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            sys.setswitchinterval(1e-4)  # as catheter-slave run does
            box = BlackBox(d, Keys(), decimate=args.decimate)
            period = 1.0 / args.rate
            costs, empty = [], []
            t0 = time.monotonic()
            k = 0
            while (now := time.monotonic()) - t0 < args.duration:
                servo = encode("servo", {"v": 1, "seq": k, "stamp": time.time(), "mode": "force", "value": 0.196,
                                         "motion_compensation": True, "lease": "a" * 16})
                state = encode("measured", {"v": 1, "seq": k, "stamp": time.time(), **MEASURED}, validate=False)
                c0 = time.perf_counter()
                box.input("master/servo", now, servo, True, None)
                box.state(state)
                c1 = time.perf_counter()
                time.sleep(0)  # the same interval around no work: what the machine itself adds
                c2 = time.perf_counter()
                costs.append(c1 - c0)
                empty.append(c2 - c1)
                k += 1
                time.sleep(max(t0 + k * period - time.monotonic(), 0.0))
            os.write(w, json.dumps({"ticks": k, "t_end": time.time(), "path": str(box.path),
                                    "costs_us": np.percentile(np.array(costs) * 1e6, [50, 99]).tolist(),
                                    "empty_us": np.percentile(np.array(empty) * 1e6, [50, 99]).tolist()}).encode())
            os.close(w)
            time.sleep(10)  # killed here
            os._exit(0)
        os.close(w)
        info = json.loads(os.read(r, 1 << 16))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        size = os.path.getsize(info["path"])
        log = read_blackbox(info["path"])
        states, inputs = log.get("slave/measured", []), log.get("blackbox/input", [])
        last = max(s["_log_time"] for s in states) if states else 0.0
        out = {"rate_hz": args.rate, "duration_s": args.duration, "ticks": info["ticks"],
               "call_p50_us": info["costs_us"][0], "call_p99_us": info["costs_us"][1],
               "yield_p50_us": info["empty_us"][0], "yield_p99_us": info["empty_us"][1],
               "bytes_per_s": size / args.duration, "unflushed_s": info["t_end"] - last,
               "states_read": len(states), "inputs_read": len(inputs)}
    print(json.dumps(out) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
