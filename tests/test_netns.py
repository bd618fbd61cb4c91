"""Master and slave in two network namespaces joined by a veth pair (the test makes and
removes them; root only). The addresses live only inside these namespaces."""
import json
import os
import shutil
import subprocess
import sys
import threading
import time

import pytest

from tests._teleop import SlaveProc

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                                reason="needs root and iproute2 for network namespaces")
MM = 1e-3
SLAVE_IP, MASTER_IP = "10.199.71.1", "10.199.71.2"


def ip(*args):
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=20)


@pytest.fixture
def netns():
    tag = str(os.getpid() % 100000)
    a, b = f"cathS{tag}", f"cathM{tag}"
    va, vb = f"vs{tag}", f"vm{tag}"
    try:
        ip("netns", "add", a)
        ip("netns", "add", b)
        ip("link", "add", va, "type", "veth", "peer", "name", vb)
        ip("link", "set", va, "netns", a)
        ip("link", "set", vb, "netns", b)
        ip("-n", a, "addr", "add", f"{SLAVE_IP}/24", "dev", va)
        ip("-n", b, "addr", "add", f"{MASTER_IP}/24", "dev", vb)
        for ns, dev in ((a, va), (b, vb)):
            ip("-n", ns, "link", "set", dev, "up")
            ip("-n", ns, "link", "set", "lo", "up")
        yield {"slave_ns": a, "master_ns": b, "master_dev": vb}
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)


def credentials(tmp_path):
    """Off loopback the slave refuses to run unauthenticated: a user/password dictionary."""
    (tmp_path / "users.txt").write_text("master:m-pw\nslave:s-pw\n")
    (tmp_path / "m-pw").write_text("m-pw\n")
    (tmp_path / "s-pw").write_text("s-pw\n")
    return (("--user", "slave", "--password-file", str(tmp_path / "s-pw"), "--auth-dictionary",
             str(tmp_path / "users.txt")), ("--user", "master", "--password-file", str(tmp_path / "m-pw")))


def run_master(ns, endpoint, script, tmp_path, extra=()):
    cmd = ["ip", "netns", "exec", ns, sys.executable, "-m", "master.cli", "console", "--connect", endpoint,
           "--script", str(script), "--no-console", "--json", "--rate", "250", *extra]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=os.getcwd())
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_session_across_two_namespaces_and_a_cut_veth_link(netns, tmp_path):
    script = tmp_path / "s.toml"
    script.write_text('end = 5.0\n[[step]]\nat = 0.0\ncommand = "enable"\n'
                      '[[step]]\nat = 0.1\nmode = "handle"\nvalue_mm = 3.0\n')
    endpoint = f"tcp/{SLAVE_IP}:7447"
    slave_auth, master_auth = credentials(tmp_path)
    with SlaveProc(endpoint, *slave_auth, prefix=("ip", "netns", "exec", netns["slave_ns"])) as slave:
        assert slave.ready["listen"] == [endpoint]
        # cut the master's side of the veth pair for 0.6 s in the middle of the session
        def cut():
            time.sleep(2.5)
            ip("-n", netns["master_ns"], "link", "set", netns["master_dev"], "down")
            time.sleep(0.6)
            ip("-n", netns["master_ns"], "link", "set", netns["master_dev"], "up")
        t = threading.Thread(target=cut)
        t.start()
        summary = run_master(netns["master_ns"], endpoint, script, tmp_path,
                             ["--log", str(tmp_path / "s.mcap"), *master_auth])
        t.join()
    assert summary["measured_received"] > 500
    assert summary["commands"] == ["enable"]
    # the slave reached the target across the namespaces, then lost the master's stream when
    # the link went down and latched safe hold (the watchdog), which the master sees after restore
    from master.session_log import read_session
    measured = read_session(tmp_path / "s.mcap")["slave/measured"]
    reached = [m for m in measured if m["mode"] == "handle" and abs(m["handle"] - 3.0 * MM) < 0.2 * MM]
    assert reached
    assert "watchdog" in summary["final"]["faults"] and summary["final"]["mode"] == "hold"
