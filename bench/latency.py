"""Master → slave → master latency over real Zenoh on loopback: ``servo → measured`` round trip.

Starts ``catheter-slave --sim`` as a separate process (fixed tissue, no calibration), streams
``master/servo`` at ``--rate`` Hz for ``--seconds`` from this process and pairs every servo
``seq`` the slave echoes in ``slave/measured`` with its send time. The slave reports how long
it held each target before publishing (it publishes once per loop tick, so a target waits up
to one period for the next tick): ``p50_us``/``p99_us`` are the round trip without that wait
(the transport's), ``raw_p50_us``/``raw_p99_us`` include it. ``lost`` counts servo messages
the slave never received plus measured messages missing from their sequence. ``--tls``
repeats it over mutual TLS (certificates made with openssl in a temp folder).

    python bench/latency.py --json [--tls | --both] [--seconds 10] [--rate 500] [--realtime]
    python bench/latency.py --json --via-router [--tls]   # peer to peer, then through a router
    python bench/latency.py --json --cut-trials 5     # link cut -> safe hold, ms
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time

import _bench  # first: import path (bench/sim.py must not shadow the sim package)
import numpy as np

from shared.contract.keys import Keys
from shared.contract.transport import TlsOptions, TransportOptions, open_session
from master.link import MasterLink


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(seconds: float, rate: float, tls: bool, realtime: bool = False, via_router: bool = False) -> dict:
    """``via_router``: slave and master are clients of a ``catheter-router`` on loopback."""
    sys.setswitchinterval(1e-4)
    port = _free_port()
    tmp = tempfile.TemporaryDirectory()
    proto = "tls/localhost" if tls else "tcp/127.0.0.1"
    slave_args, master_tls, tls_args = [], None, []
    if tls:
        from shared.contract.devcerts import make_pki
        pki = make_pki(tmp.name)
        tls_args = ["--tls-ca", pki["ca"]["cert"], "--tls-cert", pki["slave"]["cert"], "--tls-key", pki["slave"]["key"]]
        slave_args = list(tls_args)
        master_tls = TlsOptions(pki["ca"]["cert"], pki["master"]["cert"], pki["master"]["key"])
    chrt = ["chrt", "-f", "20"] if realtime else []
    if realtime:  # both ends under SCHED_FIFO, as a control station would run them
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
    router = None
    if via_router:
        router = subprocess.Popen([*chrt, sys.executable, "-m", "router.cli", "--listen", f"{proto}:{port}",
                                   "--duration", str(seconds + 60), *tls_args], stdout=subprocess.PIPE, text=True)
        if not router.stdout.readline():
            raise RuntimeError("router did not start")
        where = ["--mode", "client", "--connect", f"{proto}:{port}"]
    else:
        where = ["--listen", f"{proto}:{port}"]
    cmd = [*chrt, sys.executable, "-m", "slave.cli", "run", "--sim", "--calibration", "none", "--tissue-motion",
           "fixed", *where, "--duration", str(seconds + 30), *slave_args]
    slave = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        if not slave.stdout.readline():
            raise RuntimeError("slave did not start")
        session = open_session(TransportOptions(mode="client" if via_router else "peer", connect=(f"{proto}:{port}",),
                                                tls=master_tls))
        link = MasterLink(session, Keys())
        t0 = time.monotonic()
        while not link.slave_alive and time.monotonic() - t0 < 10:
            time.sleep(0.01)
        link.send_command("enable")
        warm = time.monotonic() + 0.5  # keep the watchdog fed while the link settles
        while time.monotonic() < warm:
            link.send_servo("hold", 0.0, False)
            time.sleep(0.002)
        link.rtt.clear()
        link.rtt_raw.clear()
        first_seq = None
        period = 1.0 / rate
        deadline = time.monotonic()
        end = deadline + seconds
        sent_before = link.servo_sent
        received_before = (link.snapshot().get("measured") or {}).get("servo_received", 0)
        link.stats.measured_gaps = 0
        while time.monotonic() < end:
            msg = link.send_servo("hold", 0.0, False)
            first_seq = msg["seq"] if first_seq is None else first_seq
            deadline += period
            rest = deadline - time.monotonic()
            if rest > 0:  # sleep, never spin: a spinning thread would hold the GIL from Zenoh's callbacks
                time.sleep(rest)
        time.sleep(0.3)
        sent = link.servo_sent - sent_before
        received = (link.snapshot().get("measured") or {}).get("servo_received", 0) - received_before
        rtt = np.array(link.rtt) * 1e6
        raw = np.array(link.rtt_raw) * 1e6
        out = {
            "tls": tls, "via_router": via_router, "rate_hz": rate, "seconds": seconds, "servo_sent": sent, "servo_received": received,
            "measured_gaps": link.stats.measured_gaps, "lost": int(max(sent - received, 0) + link.stats.measured_gaps),
            "round_trips": int(rtt.size),
            "p50_us": float(np.percentile(rtt, 50)), "p99_us": float(np.percentile(rtt, 99)),
            "raw_p50_us": float(np.percentile(raw, 50)), "raw_p99_us": float(np.percentile(raw, 99)),
        }
        link.close()
        session.close()
        return out
    finally:
        for proc in (slave, router):
            if proc is not None:
                proc.terminate()
                proc.wait(timeout=10)
        tmp.cleanup()


def cut_to_hold(trials: int) -> dict:
    """Cut the link (sim.linkproxy) under a 500 Hz target stream; time from the cut to the first
    ``slave/measured`` showing the watchdog's safe hold (slave's stamp; same host clock), ms."""
    import json as _json
    from sim.linkproxy import LinkProxy
    out = []
    for _ in range(trials):
        port, pport = _free_port(), _free_port()
        slave = subprocess.Popen([sys.executable, "-m", "slave.cli", "run", "--sim", "--calibration", "none",
                                  "--tissue-motion", "fixed", "--listen", f"tcp/127.0.0.1:{port}", "--duration", "60"],
                                 stdout=subprocess.PIPE, text=True)
        try:
            slave.stdout.readline()
            with LinkProxy(f"127.0.0.1:{pport}", f"127.0.0.1:{port}", "tcp") as proxy:
                s1 = open_session(TransportOptions(connect=(f"tcp/127.0.0.1:{pport}",)))
                s2 = open_session(TransportOptions(connect=(f"tcp/127.0.0.1:{port}",)))
                hold = []
                link = MasterLink(s1, Keys())
                observer = MasterLink(s2, Keys(), on_message=lambda ch, t, p: hold.append(_json.loads(p))
                                      if ch == "slave/measured" and not hold and "watchdog" in _json.loads(p)["faults"]
                                      else None)
                t0 = time.monotonic()
                while not (link.slave_alive and observer.slave_alive) and time.monotonic() - t0 < 10:
                    time.sleep(0.01)
                link.send_command("enable")
                end = time.monotonic() + 0.8
                while time.monotonic() < end:
                    link.send_servo("handle", 0.003, False)
                    time.sleep(0.002)
                t_cut = time.time()
                proxy.cut()
                t0 = time.monotonic()
                while not hold and time.monotonic() - t0 < 2:
                    time.sleep(0.001)
                if hold:
                    out.append((hold[0]["stamp"] - t_cut) * 1e3)
                for l, s in ((link, s1), (observer, s2)):
                    l.close()
                    s.close()
        finally:
            slave.terminate()
            slave.wait(timeout=10)
    return {"cut_to_safe_hold_ms": [round(v, 1) for v in out], "max_ms": round(max(out), 1) if out else None,
            "watchdog_timeout_ms": 100.0, "trials": trials}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=500.0)
    p.add_argument("--tls", action="store_true", help="only over mutual TLS")
    p.add_argument("--both", action="store_true", help="TCP, then TLS")
    p.add_argument("--via-router", action="store_true",
                   help="peer to peer, then through a catheter-router on loopback (slave and master its clients), "
                        "in one run: {\"peer\": {...}, \"router\": {...}, \"router_over_peer_p50\": ratio}")
    p.add_argument("--realtime", action="store_true", help="run slave and master under SCHED_FIFO (root)")
    p.add_argument("--cut-trials", type=int, metavar="N",
                   help="instead: cut the link N times and report the time to the slave's safe hold")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    if a.cut_trials:
        out = cut_to_hold(a.cut_trials)
        _bench.emit(out, a.json)
        return 0
    if a.via_router:
        if a.both:
            print("error: --via-router: use --tls or not, not --both", file=sys.stderr)
            return 2
        peer = measure(a.seconds, a.rate, a.tls, a.realtime)
        routed = measure(a.seconds, a.rate, a.tls, a.realtime, via_router=True)
        _bench.emit({"peer": peer, "router": routed, "router_over_peer_p50": routed["p50_us"] / peer["p50_us"],
                     "router_over_peer_p99": routed["p99_us"] / peer["p99_us"]}, a.json)
        return 0
    runs = [False, True] if a.both else [a.tls]
    results = [measure(a.seconds, a.rate, tls, a.realtime) for tls in runs]
    out = results[0] if len(results) == 1 else {"tcp": results[0], "tls": results[1]}
    _bench.emit(out, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
