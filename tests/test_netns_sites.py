"""Three sites in three network namespaces, joined through a ``catheter-router`` (root only).

Operator site (master) ── veth ── router site (``catheter-router``) ── veth ── catheter site
(simulated slave, and a passive observer of its state). The operator's link to the router runs
through the userspace link proxy, which adds 50 ± 15 ms each way (there is no ``tc netem``).
Every endpoint off loopback is authenticated (user/password; the router's access control
lets only ``op`` command and only ``slave`` speak for cath0). A scripted session holds 20 gf;
the operator's link is cut, then the router restarted: each time the slave falls to safe hold
and stays there until the operator resets and enables it again.
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

from shared.units import GF
from tests._observe import read_rows

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                                reason="needs root and iproute2 for network namespaces")
OP_IP, RT_OP_IP = "10.199.81.2", "10.199.81.1"
CA_IP, RT_CA_IP = "10.199.82.2", "10.199.82.1"
WATCHDOG_S = 0.25
"""The slave's watchdog (and target age limit) for this link: its 0.1 s loopback default leaves
35 ms for a 65 ms worst one-way delay, less than a loaded machine's scheduling stalls."""
DELAY_MS, JITTER_MS = 50.0, 15.0
MARGIN_S = 0.2
"""Windows end this long before a scripted command: the test knows the master's clock only
through the slave's first enabled state (± the link's jitter)."""
# script times (s from the master's start); the test acts at its own marks around them
T_FORCE, T_CUT, CUT_S, T_RESET1, T_RESTART, T_RESET2, T_END = 2.0, 7.0, 1.0, 9.0, 12.5, 19.5, 23.5


def ip(*args):
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=20)


@pytest.fixture
def sites():
    tag = str(os.getpid() % 100000)
    op, rt, ca = f"nr-op{tag}", f"nr-rt{tag}", f"nr-ca{tag}"
    o, ro, c, rc = f"nr-o{tag}", f"nr-ro{tag}", f"nr-c{tag}", f"nr-rc{tag}"
    try:
        for ns in (op, rt, ca):
            ip("netns", "add", ns)
            ip("-n", ns, "link", "set", "lo", "up")
        for a, b, ns_a, ip_a, ip_b in ((o, ro, op, OP_IP, RT_OP_IP), (c, rc, ca, CA_IP, RT_CA_IP)):
            ip("link", "add", a, "type", "veth", "peer", "name", b)
            ip("link", "set", a, "netns", ns_a)
            ip("link", "set", b, "netns", rt)
            ip("-n", ns_a, "addr", "add", f"{ip_a}/24", "dev", a)
            ip("-n", rt, "addr", "add", f"{ip_b}/24", "dev", b)
            ip("-n", ns_a, "link", "set", a, "up")
            ip("-n", rt, "link", "set", b, "up")
        yield {"op": op, "rt": rt, "ca": ca, "op_dev": o}
    finally:
        for ns in (op, rt, ca):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)


class Proc:
    """A process in a namespace; waits for its first stdout line when ``ready``."""

    def __init__(self, ns, *args, ready=True):
        self.p = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *args], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, cwd=os.getcwd())
        if ready and not self.p.stdout.readline():
            raise RuntimeError(f"{args[:2]} did not start: {self.p.stderr.read()[-1500:]}")

    def stop(self):
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
        try:
            return self.p.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.p.kill()
            return self.p.communicate()


def test_session_through_a_router_link_cut_and_router_restart(sites, tmp_path):
    users = tmp_path / "users.txt"
    users.write_text("op:op-pw\nslave:slave-pw\nviewer:viewer-pw\n")
    for name in ("op", "slave", "viewer"):
        (tmp_path / name).write_text(f"{name}-pw\n")
    auth = lambda name: ("--user", name, "--password-file", str(tmp_path / name))  # noqa: E731
    router_args = ("-m", "router.cli", "--listen", f"tcp/{RT_OP_IP}:7447", "--listen", f"tcp/{RT_CA_IP}:7447",
                   "--auth-dictionary", str(users), "--acl-master-user", "op", "--acl-slave-user", "slave")
    to_router = ("--mode", "client", "--connect", f"tcp/{RT_CA_IP}:7447")
    script = tmp_path / "s.toml"
    script.write_text(
        f'end = {T_END}\n'
        '[[step]]\nat = 0.0\ncommand = "enable"\n'
        '[[step]]\nat = 0.3\nmode = "handle"\nvalue_mm = 18.0\nramp_s = 1.2\n'
        f'[[step]]\nat = {T_FORCE}\nmode = "force"\nvalue_gf = 20.0\n'
        f'[[step]]\nat = {T_RESET1}\ncommand = "reset"\n[[step]]\nat = {T_RESET1 + 0.2}\ncommand = "enable"\n'
        f'[[step]]\nat = {T_RESET2}\ncommand = "reset"\n[[step]]\nat = {T_RESET2 + 0.2}\ncommand = "enable"\n')
    observed = tmp_path / "observed.jsonl"
    procs = []
    try:
        router = Proc(sites["rt"], *router_args)
        procs.append(router)
        slave = Proc(sites["ca"], "-m", "slave.cli", "run", "--sim", "--calibration", "auto", "--tissue-motion",
                     "fixed", *to_router, *auth("slave"), "--duration", "90",
                     "--set", f"limits.watchdog_timeout={WATCHDOG_S}")
        procs.append(slave)
        procs.append(Proc(sites["ca"], "-m", "tests._observe", str(observed), *to_router, *auth("viewer")))
        procs.append(Proc(sites["op"], "-m", "sim.linkproxy", "--listen", "127.0.0.1:7450", "--target",
                          f"{RT_OP_IP}:7447", "--delay-ms", str(DELAY_MS), "--jitter-ms", str(JITTER_MS)))
        master = subprocess.Popen(
            ["ip", "netns", "exec", sites["op"], sys.executable, "-m", "master.cli", "console", "--mode", "client",
             "--connect", "tcp/127.0.0.1:7450", *auth("op"), "--script", str(script), "--no-console", "--json",
             "--rate", "250", "--wait", "20", "--log", str(tmp_path / "s.mcap")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            cwd=os.getcwd())
        marks = {}

        def rows():
            return read_rows(observed) if observed.exists() else []

        def act():
            end = time.monotonic() + 40
            while time.monotonic() < end and not any(r["enabled"] for r in rows()):
                time.sleep(0.02)
            t0 = next(r["stamp"] for r in rows() if r["enabled"])  # ≈ the master's start + one delay
            marks["t0"] = t0

            def at(t):
                time.sleep(max(t0 + t - time.time(), 0.0))
            # a running `ip -batch` takes the cut at once (a new `ip` would first have to start)
            link_ctl = subprocess.Popen(["ip", "-n", sites["op"], "-batch", "-"], stdin=subprocess.PIPE, text=True)
            at(T_CUT)
            marks["cut"] = time.time()
            link_ctl.stdin.write(f"link set {sites['op_dev']} down\n")
            link_ctl.stdin.flush()
            at(T_CUT + CUT_S)
            link_ctl.stdin.write(f"link set {sites['op_dev']} up\n")
            link_ctl.stdin.close()
            link_ctl.wait(timeout=10)
            at(T_RESTART)
            marks["restart"] = time.time()
            router.p.kill()  # the router dies (a crash, a power cut) and comes back
            router.p.communicate(timeout=15)
            procs[0] = Proc(sites["rt"], *router_args)
            marks["router_back"] = time.time()
        actor = threading.Thread(target=act)
        actor.start()
        out, err = master.communicate(timeout=90)
        actor.join(timeout=60)
    finally:
        results = [p.stop() for p in procs]
    assert master.returncode == 0, err[-2000:]
    summary = json.loads(out.strip().splitlines()[-1])
    rows = read_rows(observed)
    t0 = marks["t0"]

    def window(a, b):
        return [r for r in rows if t0 + a <= r["stamp"] < t0 + b]

    # 1. the session holds 20 gf through the router (operator hop 50 ± 15 ms each way)
    held = window(T_FORCE + 3.0, T_CUT)
    assert held and all(r["mode"] == "force" for r in held), [r for r in held if r["mode"] != "force"][:3]
    mean_gf = sum(r["force_measured"] for r in held) / len(held) / GF
    assert abs(mean_gf - 20.0) < 3.0, mean_gf
    assert 2 * (DELAY_MS - JITTER_MS) * 1e3 < summary["rtt_p50_us"] < 2 * (DELAY_MS + JITTER_MS) * 1e3 + 30e3
    # 2. link cut: safe hold within the watchdog timeout + 50 ms of the cut, latched until reset
    hold = next(r for r in rows if r["stamp"] > marks["cut"] and "watchdog" in (r["faults"] or []))
    assert hold["mode"] == "hold"
    cut_to_hold = hold["stamp"] - marks["cut"]
    assert cut_to_hold <= WATCHDOG_S + 0.05, cut_to_hold
    latched = window(hold["stamp"] - t0, T_RESET1 - MARGIN_S)
    assert latched and all(r["mode"] == "hold" and r["faults"] for r in latched), \
        [r for r in latched if not (r["mode"] == "hold" and r["faults"])][:3]
    # 3. reset + enable: back to 20 gf
    again = window(T_RESET1 + 2.5, T_RESTART)
    assert again and all(r["mode"] == "force" for r in again)
    assert abs(sum(r["force_measured"] for r in again) / len(again) / GF - 20.0) < 3.0
    # 4. router restart: the slave drops to safe hold and stays there, though targets flow again,
    #    until the operator resets and enables it
    after = [r for r in rows if marks["restart"] < r["stamp"] < t0 + T_RESET2 - MARGIN_S]
    assert after, "the observer saw nothing of the slave after the router came back"
    assert all(r["mode"] == "hold" and r["faults"] for r in after), \
        [r for r in after if not (r["mode"] == "hold" and r["faults"])][:3]
    back = [r for r in after if r["master_alive"]]
    assert back and back[-1]["servo_received"] > back[0]["servo_received"]  # targets flowed again, unheeded
    final = window(T_RESET2 + 1.5, T_END)
    assert final and all(r["mode"] == "force" and r["enabled"] for r in final)
    print(json.dumps({"cut_to_hold_ms": cut_to_hold * 1e3, "mean_gf": mean_gf, "rtt_p50_us": summary["rtt_p50_us"],
                      "router_down_s": marks["router_back"] - marks["restart"]}))
