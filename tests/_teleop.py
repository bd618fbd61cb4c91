"""Helpers for the teleoperation tests: a ``catheter-slave --sim`` process, master sessions."""
from __future__ import annotations

import gc
import json
import signal
import socket
import subprocess
import sys
import time
from types import SimpleNamespace

from shared.contract.keys import Keys
from shared.contract.transport import TransportOptions, open_session


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout: float, step: float = 0.01):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()


class SlaveProc:
    """``python -m slave.cli run --sim`` with ``args``; ``prefix`` runs it through another
    command (``ip netns exec NS``). ``listen`` None: no ``--listen`` (a client of a router)."""

    def __init__(self, listen: str | None, *args: str, prefix: tuple[str, ...] = (), duration: float = 120.0,
                 calibration: str = "none"):
        """``listen``: endpoint, or None (a client: pass ``--mode client --connect ...`` in ``args``)."""
        where = ["--listen", listen] if listen else []
        cmd = [*prefix, sys.executable, "-m", "slave.cli", "run", "--sim", "--calibration", calibration,
               "--tissue-motion", "fixed", *where, "--duration", str(duration), "--stats", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"slave did not start: {self.proc.stderr.read()[-2000:]}")
        self.ready = json.loads(line)
        self.stats = None
        self.stderr = ""

    def stop(self) -> dict | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        if self.proc.returncode is not None and self.stats is not None:
            return self.stats
        try:
            out, self.stderr = self.proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, self.stderr = self.proc.communicate()
        lines = [l for l in out.splitlines() if l.startswith("{")]
        self.stats = json.loads(lines[-1]) if lines else None
        return self.stats

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


class ProxyProc:
    """``python -m sim.linkproxy --control`` from ``listen`` to ``target`` in a process of its own,
    so that the link's timing does not wait on this (master) process's interpreter lock; its
    impairment set on the way through its control commands."""

    def __init__(self, listen: str, target: str, proto: str = "tcp", delay: float = 0.0, jitter: float = 0.0,
                 seed: int | None = None):
        cmd = [sys.executable, "-m", "sim.linkproxy", "--control", "--proto", proto, "--listen", listen,
               "--target", target, "--delay-ms", str(delay * 1e3), "--jitter-ms", str(jitter * 1e3),
               *(["--seed", str(seed)] if seed is not None else [])]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        line = self.proc.stdout.readline()
        if not line.startswith("{"):
            raise RuntimeError(f"link proxy did not start: {line}{self.proc.stderr.read()[-2000:]}")

    def command(self, line: str) -> dict:
        """Send one control command; its answer (raises on a refused one)."""
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        answer = json.loads(self.proc.stdout.readline())
        if not answer["ok"]:
            raise ValueError(answer["error"])
        return answer

    def set_impairment(self, loss: float) -> None:
        self.command(f"loss {loss!r}")

    def drop_next(self, pattern: bytes, count: int) -> None:
        self.command(f"drop {pattern.decode()} {count}")

    @property
    def stats(self) -> SimpleNamespace:
        return SimpleNamespace(**self.command("stats")["stats"])

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.proc.poll() is None:
            self.proc.stdin.close()  # the end of its commands stops it
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class RouterProc:
    """``python -m router.cli`` listening on ``listen`` with ``args``; ``prefix`` as for SlaveProc."""

    def __init__(self, listen: str, *args: str, prefix: tuple[str, ...] = (), duration: float = 120.0):
        cmd = [*prefix, sys.executable, "-m", "router.cli", "--listen", listen, "--duration", str(duration), *args]
        self.listen = listen
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"router did not start: {self.proc.stderr.read()[-2000:]}")
        self.ready = json.loads(line)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def master(endpoint: str, tls=None, wait: float = 10.0, keys: Keys = Keys(), mode: str = "peer", user=None,
           password=None, acl=None, **link_kw):
    """(session, MasterLink) connected to ``endpoint``; waits for the slave's liveliness.

    This test process carries the heap of every test before it: a full collection of it on
    the sending thread would stall the master's stream past the slave's 0.1 s watchdog, which
    a console process (its own small heap) does not do. So what exists now is collected and
    frozen out of the collector first (``gc.freeze``)."""
    from master.link import MasterLink
    gc.collect()
    gc.freeze()
    session = open_session(TransportOptions(mode=mode, connect=(endpoint,), tls=tls, user=user, password=password,
                                            acl=acl))
    link = MasterLink(session, keys, **link_kw)
    wait_for(lambda: link.slave_alive and "measured" in link.latest, wait)
    return session, link


def stream(link, seconds: float, mode: str = "hold", value=0.0, rate: float = 200.0, comp: bool = False):
    """Send servo targets for ``seconds``; ``value`` may be a function of elapsed time."""
    t0 = time.monotonic()
    while (t := time.monotonic() - t0) < seconds:
        link.send_servo(mode, value(t) if callable(value) else value, comp)
        time.sleep(1.0 / rate)


def measured(link) -> dict:
    return link.snapshot().get("measured") or {}


def console(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``python -m master.cli console ARGS`` to completion."""
    return subprocess.run([sys.executable, "-m", "master.cli", "console", *args], capture_output=True, text=True,
                          timeout=timeout)
