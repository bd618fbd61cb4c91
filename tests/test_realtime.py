"""--realtime's scheduling, in a child interpreter (the test process itself stays time-shared):
the control thread under SCHED_FIFO, the other Python threads that may hold the interpreter
lock (a driver's reader) one level below it, a worker process forked afterwards time-shared."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, os, threading, time
from slave.realtime import lock_holders, make_realtime
from slave.worker import LatestWorker
stop = threading.Event()
reader = threading.Thread(target=stop.wait, name="driver-reader", daemon=True)
reader.start()
st = make_realtime(80, lock_memory=False, helpers=lock_holders())
worker = LatestWorker(lambda _: os.sched_getscheduler(0), "policy-probe", backend="process")
worker.submit(None)
deadline = time.monotonic() + 10
while worker.latest() is None and time.monotonic() < deadline:
    time.sleep(0.01)
print(json.dumps({"fifo": st.sched_fifo, "problems": list(st.problems),
                  "main": os.sched_getscheduler(0), "main_prio": os.sched_getparam(0).sched_priority,
                  "reader": os.sched_getscheduler(reader.native_id),
                  "reader_prio": os.sched_getparam(reader.native_id).sched_priority,
                  "worker": worker.latest().value, "helpers": [t.name for t in lock_holders()]}))
worker.close()
stop.set()
"""


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no SCHED_FIFO on this platform")
def test_realtime_puts_the_loop_and_the_lock_holders_under_fifo_and_forked_workers_stay_time_shared():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    if not r["fifo"]:
        pytest.skip(f"SCHED_FIFO refused here: {r['problems']}")
    assert r["main"] == os.SCHED_FIFO and r["main_prio"] == 80
    assert "driver-reader" in r["helpers"]
    assert r["reader"] == os.SCHED_FIFO and r["reader_prio"] == 79
    assert r["worker"] in (os.SCHED_BATCH, os.SCHED_OTHER)  # not the control thread's FIFO
