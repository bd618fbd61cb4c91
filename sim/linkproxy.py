"""Userspace link impairment between two endpoints (these kernels have no ``tc netem``).

``LinkProxy`` listens on ``listen`` and forwards to ``target``, TCP or UDP, adding a delay of
``delay ± jitter`` s (uniform) to every chunk/datagram, dropping ``loss`` of UDP datagrams,
and cutting/restoring the link on demand (``cut()``: everything in flight and everything new
is discarded, TCP connections are reset; ``restore()``). ``drop_next(pattern, n)`` loses the next
``n`` UDP datagrams that carry ``pattern`` (a targeted loss: one message kind, on an unencrypted link). On TCP the byte stream keeps its
order: a chunk never overtakes the one before it, so jitter shows as varying delay, as on a
real single-path link; UDP datagrams keep their order too (Zenoh's UDP link does not survive
reordering), only losses are random. Runs in its own threads; ``stats`` counts what passed and what was dropped.

``python -m sim.linkproxy --proto tcp --listen 127.0.0.1:A --target 127.0.0.1:B --delay-ms 30
--jitter-ms 10 [--loss 0.02] [--control]`` runs one from the command line, in a process of its
own (SIGINT/SIGTERM stops it); with ``--control`` it takes the impairment commands on standard
input (``CONTROL_HELP``). A link run beside a busy Python process (a master decoding its
stream) shares that process's interpreter lock, and its delivery then waits on it.
"""
from __future__ import annotations

import argparse
import heapq
import json
import math
import random
import selectors
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"address: expected HOST:PORT, got {text!r}")
    return host, int(port)


@dataclass
class ProxyStats:
    forwarded: int = 0
    dropped_loss: int = 0
    dropped_cut: int = 0
    dropped_match: int = 0
    connections: int = 0
    bytes: int = 0


@dataclass(order=True)
class _Item:
    due: float
    order: int
    dest: object = field(compare=False)
    data: bytes = field(compare=False)
    addr: object = field(compare=False, default=None)
    epoch: int = field(compare=False, default=0)


def _check_impairment(proto: str, delay: float, jitter: float, loss: float) -> None:
    """ValueError unless delay ≥ jitter ≥ 0 s, loss in [0, 1), and loss only on UDP."""
    if not all(math.isfinite(v) for v in (delay, jitter, loss)):
        raise ValueError(f"delay, jitter, loss: finite numbers, got {delay}, {jitter}, {loss}")
    if delay < 0 or jitter < 0 or jitter > delay:
        raise ValueError(f"delay/jitter: need delay >= jitter >= 0 s, got {delay}, {jitter}")
    if not 0.0 <= loss < 1.0:
        raise ValueError(f"loss: a fraction in [0, 1), got {loss}")
    if loss and proto == "tcp":
        raise ValueError("loss: UDP only (TCP retransmits; cut() the link instead)")


class LinkProxy:
    def __init__(self, listen: str, target: str, proto: str = "tcp", delay: float = 0.0, jitter: float = 0.0,
                 loss: float = 0.0, seed: int | None = None) -> None:
        if proto not in ("tcp", "udp"):
            raise ValueError(f"proto: 'tcp' or 'udp', got {proto!r}")
        _check_impairment(proto, delay, jitter, loss)
        self.listen, self.target, self.proto = _addr(listen), _addr(target), proto
        self.delay, self.jitter, self.loss = delay, jitter, loss
        self._rng = random.Random(seed)
        self.stats = ProxyStats()
        self._cut = threading.Event()
        self._stop = threading.Event()
        self._epoch = 0
        self._drop_pattern: bytes | None = None
        self._drop_left = 0
        self._queue: list[_Item] = []
        self._qlock = threading.Condition()
        self._order = 0
        self._last_due: dict[int, float] = {}
        self._conns: list[tuple[socket.socket, socket.socket]] = []
        self._threads: list[threading.Thread] = []
        self._sel = selectors.DefaultSelector()
        if proto == "tcp":
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind(self.listen)
            self._server.listen(16)
        else:
            self._server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._server.bind(self.listen)
            self._udp_peers: dict[tuple, socket.socket] = {}
        self._server.setblocking(False)
        self.address = self._server.getsockname()

    # ------------------------------------------------------------------ control
    def start(self) -> "LinkProxy":
        for fn in (self._io_loop, self._delivery_loop):
            t = threading.Thread(target=fn, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def cut(self) -> None:
        """Drop everything in flight and everything new; reset TCP connections."""
        self._cut.set()
        with self._qlock:
            self.stats.dropped_cut += len(self._queue)
            self._queue.clear()
            self._epoch += 1
        for a, b in list(self._conns):
            for s in (a, b):
                try:
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
                    s.close()
                except OSError:
                    pass
        self._conns.clear()

    def restore(self) -> None:
        self._cut.clear()

    def drop_next(self, pattern: bytes, count: int = 1) -> None:
        """Lose the next ``count`` UDP datagrams (either direction) whose bytes contain ``pattern``."""
        if self.proto != "udp":
            raise ValueError("drop_next: only for UDP (a TCP stream cannot lose part of itself)")
        if not pattern or count < 0:
            raise ValueError(f"drop_next: a non-empty pattern and count >= 0, got {pattern!r}, {count}")
        with self._qlock:
            self._drop_pattern, self._drop_left = bytes(pattern), int(count)

    def set_impairment(self, delay: float | None = None, jitter: float | None = None, loss: float | None = None) -> None:
        """Change the delay (s), jitter (s) or loss share on the way; ValueError (nothing changed)
        on values the constructor would refuse."""
        delay = self.delay if delay is None else delay
        jitter = self.jitter if jitter is None else jitter
        loss = self.loss if loss is None else loss
        _check_impairment(self.proto, delay, jitter, loss)
        self.delay, self.jitter, self.loss = delay, jitter, loss

    def close(self) -> None:
        self._stop.set()
        with self._qlock:
            self._qlock.notify_all()
        self.cut()
        for t in self._threads:
            t.join(timeout=2)
        self._server.close()
        if self.proto == "udp":
            for s in self._udp_peers.values():
                s.close()

    def __enter__(self) -> "LinkProxy":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _schedule(self, dest, data: bytes, addr=None, stream_key: int | None = None) -> None:
        if self._cut.is_set():
            self.stats.dropped_cut += 1
            return
        if self.proto == "udp" and self.loss and self._rng.random() < self.loss:
            self.stats.dropped_loss += 1
            return
        if self._drop_left and self._drop_pattern in data:
            with self._qlock:
                if self._drop_left:
                    self._drop_left -= 1
                    self.stats.dropped_match += 1
                    return
        due = time.monotonic() + self.delay + (self._rng.uniform(-self.jitter, self.jitter) if self.jitter else 0.0)
        with self._qlock:
            if stream_key is not None:  # a byte stream keeps its order
                due = max(due, self._last_due.get(stream_key, 0.0))
                self._last_due[stream_key] = due
            self._order += 1
            heapq.heappush(self._queue, _Item(due, self._order, dest, data, addr, self._epoch))
            self._qlock.notify()

    def _delivery_loop(self) -> None:
        while not self._stop.is_set():
            with self._qlock:
                while not self._queue and not self._stop.is_set():
                    self._qlock.wait(0.1)
                if self._stop.is_set():
                    return
                item = self._queue[0]
                wait = item.due - time.monotonic()
                if wait > 0:
                    self._qlock.wait(min(wait, 0.05))
                    continue
                heapq.heappop(self._queue)
                if item.epoch != self._epoch:
                    continue
            try:
                if item.addr is None:
                    item.dest.sendall(item.data)
                else:
                    item.dest.sendto(item.data, item.addr)
                self.stats.forwarded += 1
                self.stats.bytes += len(item.data)
            except OSError:
                pass

    def _io_loop(self) -> None:
        sel = self._sel
        sel.register(self._server, selectors.EVENT_READ, ("server", None))
        while not self._stop.is_set():
            for key, _ in sel.select(timeout=0.05):
                kind, other = key.data
                sock = key.fileobj
                try:
                    if kind == "server" and self.proto == "tcp":
                        client, _ = self._server.accept()
                        if self._cut.is_set():
                            client.close()
                            continue
                        try:
                            upstream = socket.create_connection(self.target, timeout=2)
                        except OSError:  # nobody at the target (a restarting router): refuse, as it would
                            client.close()
                            continue
                        for s in (client, upstream):
                            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                            s.setblocking(False)
                        self._conns.append((client, upstream))
                        self.stats.connections += 1
                        sel.register(client, selectors.EVENT_READ, ("tcp", upstream))
                        sel.register(upstream, selectors.EVENT_READ, ("tcp", client))
                    elif kind == "server":  # UDP from a client: forward from a per-client socket
                        data, addr = self._server.recvfrom(65536)
                        up = self._udp_peers.get(addr)
                        if up is None:
                            up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                            up.connect(self.target)
                            up.setblocking(False)
                            self._udp_peers[addr] = up
                            sel.register(up, selectors.EVENT_READ, ("udp_up", addr))
                        self._schedule(up, data, addr=None, stream_key=id(up))
                    elif kind == "udp_up":
                        data = sock.recv(65536)
                        self._schedule(self._server, data, addr=other, stream_key=-id(sock))
                    else:
                        data = sock.recv(65536)
                        if not data:
                            raise OSError("closed")
                        self._schedule(other, data, stream_key=id(sock))
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    if kind == "tcp":
                        for s in (sock, other):
                            try:
                                sel.unregister(s)
                            except (KeyError, ValueError):
                                pass
                            try:
                                s.close()
                            except OSError:
                                pass
            # forget sockets closed by cut()
            for key in list(sel.get_map().values()):
                if key.fileobj is not self._server and getattr(key.fileobj, "fileno", lambda: -1)() == -1:
                    try:
                        sel.unregister(key.fileobj)
                    except (KeyError, ValueError):
                        pass


CONTROL_HELP = "loss FRACTION | delay MS | jitter MS | drop PATTERN COUNT | cut | restore | stats"
"""The ``--control`` commands, one per line on standard input; each is answered with a JSON line."""


def control(proxy: LinkProxy, line: str) -> dict:
    """Apply one ``--control`` command to ``proxy``: the JSON-ready answer (``ok``, and ``error`` or
    ``stats``)."""
    words = line.split()
    try:
        if not words:
            raise ValueError("empty command")
        verb, args = words[0], words[1:]
        if verb in ("loss", "delay", "jitter") and len(args) == 1:
            value = float(args[0])
            proxy.set_impairment(**{verb: value if verb == "loss" else value / 1e3})  # delay, jitter in ms
        elif verb == "drop" and len(args) == 2:
            proxy.drop_next(args[0].encode(), int(args[1]))
        elif verb in ("cut", "restore") and not args:
            (proxy.cut if verb == "cut" else proxy.restore)()
        elif verb != "stats" or args:
            raise ValueError(f"unknown command {line.strip()!r} (commands: {CONTROL_HELP})")
    except ValueError as exc:
        return {"control": line.strip(), "ok": False, "error": str(exc)}
    return {"control": line.strip(), "ok": True, "stats": dict(proxy.stats.__dict__)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.linkproxy", description=__doc__.split("\n\n")[0])
    p.add_argument("--proto", choices=("tcp", "udp"), default="tcp")
    p.add_argument("--listen", required=True, metavar="HOST:PORT")
    p.add_argument("--target", required=True, metavar="HOST:PORT")
    p.add_argument("--delay-ms", type=float, default=0.0)
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--loss", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=None, help="seed of the jitter and loss draws")
    p.add_argument("--control", action="store_true",
                   help=f"take commands on standard input ({CONTROL_HELP}); its end stops the proxy")
    a = p.parse_args(argv)
    try:
        proxy = LinkProxy(a.listen, a.target, a.proto, a.delay_ms / 1e3, a.jitter_ms / 1e3, a.loss, seed=a.seed).start()
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", flush=True)
        return 2
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    print(json.dumps({"listen": "%s:%d" % proxy.address[:2], "target": a.target}), flush=True)
    if a.control:
        def serve() -> None:
            for line in sys.stdin:
                if line.strip():
                    print(json.dumps(control(proxy, line)), flush=True)
            done.set()  # whoever drove it has gone
        threading.Thread(target=serve, name="linkproxy-control", daemon=True).start()
    done.wait()
    proxy.close()
    print(json.dumps(proxy.stats.__dict__), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
