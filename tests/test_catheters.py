"""Several catheters behind one Zenoh router: discovery by liveliness, a console attached to one
catheter moves only that one, a second console on it is refused (the slave's lease), and the
console clamps its targets to the slave's published limits. Real processes on loopback."""
import json
import subprocess
import sys
import time

import pytest

from shared.contract.keys import Keys
from tests._teleop import RouterProc, SlaveProc, console, free_port, master, measured, stream, wait_for

MM = 1e-3
GF = 9.80665e-3


def script(tmp_path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


HANDLE_SCRIPT = """end = {end}
[[step]]
at = 0.0
command = "enable"
[[step]]
at = 0.2
mode = "handle"
value_mm = 5.0
ramp_s = 0.5
"""


@pytest.fixture
def two_slaves():
    ep = f"tcp/127.0.0.1:{free_port()}"
    with RouterProc(ep):  # catheter-router
        slaves = [SlaveProc(None, "--id", cid, "--mode", "client", "--connect", ep) for cid in ("cath0", "cath1")]
        try:
            yield ep, slaves
        finally:
            for s in slaves:
                s.stop()


def test_console_on_cath1_moves_only_cath1_and_a_second_console_is_refused(tmp_path, two_slaves):
    ep, (cath0, cath1) = two_slaves
    client = ("--mode", "client", "--connect", ep)
    # discovery: both slaves are listed by their liveliness tokens
    out = console(*client, "--list", "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.splitlines()[-1]) == {"catheters": ["cath0", "cath1"]}
    # without --id and with two catheters live, a scripted console must be told which
    s_short = script(tmp_path, "short.toml", HANDLE_SCRIPT.format(end=1.0))
    out = console(*client, "--script", s_short, "--no-console")
    assert out.returncode == 2 and "--id" in out.stderr and "cath0, cath1" in out.stderr
    assert "Traceback" not in out.stderr

    # read-only observers of both catheters, through the router
    views = {cid: master(ep, keys=Keys(cid), mode="client") for cid in ("cath0", "cath1")}
    peak = {"cath0": 0.0, "cath1": 0.0}  # highest handle each catheter reported

    def watcher(cid):
        def on_message(channel, t_ns, payload):
            if channel == "slave/measured":
                peak[cid] = max(peak[cid], json.loads(payload)["handle"] or 0.0)
        return on_message
    for cid, (_, link) in views.items():
        link.on_message = watcher(cid)
    try:
        s_long = script(tmp_path, "long.toml", HANDLE_SCRIPT.format(end=4.0))
        first = subprocess.Popen([sys.executable, "-m", "master.cli", "console", *client, "--id", "cath1",
                                  "--script", s_long, "--no-console", "--json"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert wait_for(lambda: measured(views["cath1"][1]).get("lease_holder"), 20.0)
            second = console(*client, "--id", "cath1", "--script", s_short, "--no-console", "--json")
            err = second.stderr.strip().splitlines()
            assert second.returncode == 2 and len(err) == 1, second.stderr
            assert "refused" in err[0] and "commanded by" in err[0] and "one commanding master" in err[0]
            out, errs = first.communicate(timeout=40)
        finally:
            if first.poll() is None:
                first.kill()
        assert first.returncode == 0, errs
        summary = json.loads(out.splitlines()[-1])
        assert summary["id"] == "cath1" and summary["servo_sent"] > 500
        # nothing refused but for a target a loaded machine delivered late (judged stale)
        assert set(summary["slave_refused"]) <= {"master/servo stale"}
        assert sum(summary["slave_refused"].values()) < 0.02 * summary["servo_sent"]
        m1, m0 = measured(views["cath1"][1]), measured(views["cath0"][1])
        # cath1 followed its console to 5 mm; cath0 received nothing and never moved
        assert summary["final"]["handle_mm"] == pytest.approx(5.0, abs=0.2)
        assert m1["rejected"] == sum(summary["slave_refused"].values())
        assert peak["cath1"] == pytest.approx(5.0 * MM, abs=0.2 * MM) and peak["cath0"] == 0.0
        assert m0["servo_received"] == 0 and not m0["enabled"] and m0["handle_setpoint"] == 0.0
        assert m0["operating_state"] == "DISABLED" and m0["lease_holder"] is None
    finally:
        for s, link in views.values():
            link.close()
            s.close()


def test_lease_goes_to_one_link_and_frees_when_it_closes():
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    with SlaveProc(ep) as slave:
        s1, a = master(ep)
        s2, b = master(ep)
        try:
            a.acquire()
            with pytest.raises(ValueError, match="commanded by"):
                b.acquire()
            # the refused master's targets and commands are rejected (its e-stop would be obeyed)
            base = measured(a)["rejected"]
            b.send_command("enable")
            for _ in range(20):
                b.send_servo("handle", 3.0 * MM, False)
            assert wait_for(lambda: measured(a)["rejected"] >= base + 21, 3.0)
            assert not measured(a)["enabled"]
            a.send_command("enable")
            stream(a, 0.6, "handle", 2.0 * MM)
            m = measured(a)
            assert m["enabled"] and m["operating_state"] == "ENABLED" and m["is_homed"], json.dumps([m, list(a.events)[-6:]])
            assert m["lease_holder"] == a.name and m["clock_offset"] == pytest.approx(0.0, abs=0.01)
            a.close()
            s1.close()
            b.acquire()  # given back on close: the next console may command (after a reset)
            assert wait_for(lambda: "master_lost" in measured(b)["faults"], 2.0)
            assert measured(b)["operating_state"] == "FAULT"
            b.send_command("reset")
            b.send_command("enable")
            stream(b, 0.3, "handle", 2.0 * MM)
            assert measured(b)["enabled"] and measured(b)["faults"] == []
        finally:
            b.close()
            s2.close()


def test_console_clamps_a_60gf_request_to_the_slaves_cap_and_the_slave_rejects_nothing(tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    s = script(tmp_path, "force.toml", 'end = 2.5\n[[step]]\nat = 0.0\ncommand = "enable"\n'
                                       '[[step]]\nat = 0.1\nmode = "force"\nvalue_gf = 60.0\n'
                                       '[[step]]\nat = 2.3\ncommand = "disable"\n')
    with SlaveProc(ep, calibration="auto") as slave:
        out = console("--connect", ep, "--script", s, "--no-console", "--json")
        assert out.returncode == 0, out.stderr
        summary = json.loads(out.stdout.splitlines()[-1])
    cap = 40.0 * GF  # the slave's limits.force_target_max, as its slave/config publishes it
    assert summary["max_sent"]["force"] == pytest.approx(cap, rel=1e-12) and summary["clamped"] > 500
    # nothing refused (but for a target a loaded machine delivered late, judged stale)
    assert set(summary["slave_refused"]) <= {"master/servo stale"}
    assert summary["final"]["rejected"] == sum(summary["slave_refused"].values()) < 0.02 * summary["servo_sent"]
    assert summary["final"]["faults"] == []
    notes = [line for line in out.stderr.splitlines() if "beyond the slave's limit" in line]
    assert len(notes) == 1 and "60.0 gf" in notes[0] and "40.0 gf" in notes[0]  # said once
    assert slave.stats["rejected"] == summary["final"]["rejected"]
