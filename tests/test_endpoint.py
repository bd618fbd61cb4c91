"""Slave endpoint over real Zenoh: the slave is a separate process (``catheter-slave --sim``),
this test process is the master. Targets, queryables, liveliness, hostile input, link cut."""
import json
import random
import time

import pytest

from sim.linkproxy import LinkProxy
from tests._teleop import ProxyProc, SlaveProc, free_port, master, measured, stream, wait_for

MM = 1e-3


@pytest.fixture
def slave():
    port = free_port()
    s = SlaveProc(f"tcp/127.0.0.1:{port}")
    s.endpoint = f"tcp/127.0.0.1:{port}"
    s.port = port
    yield s
    s.stop()


def test_targets_move_the_handle_and_queryables_answer(slave):
    session, link = master(slave.endpoint)
    try:
        assert link.slave_alive
        assert measured(link)["enabled"] is False
        link.send_command("enable")
        stream(link, 1.5, "handle", 4.0 * MM)
        m = measured(link)
        assert m["enabled"] and m["mode"] == "handle" and m["faults"] == []
        assert m["handle"] == pytest.approx(4.0 * MM, abs=0.2 * MM)
        assert m["master_alive"] is True  # the slave sees the master's liveliness token
        fb = link.latest["feedback"]
        assert set(fb) >= {"v", "seq", "stamp", "force", "band"}
        cfg = link.query("config")
        assert cfg["rate_hz"] == 500.0 and cfg["limits"]["watchdog_timeout"] == 0.1
        assert link.query("calibration") == {"calibration": None}
        # what the slave publishes without checking on its hot path conforms to the schemas
        import jsonschema
        from shared.contract.messages import SCHEMAS
        for name in ("measured", "feedback"):
            jsonschema.validate(link.latest[name], SCHEMAS[name])
        assert link.stats.malformed == 0
        assert link.stats.measured_gaps <= 0.01 * link.stats.measured_received  # drop-under-congestion, rare
    finally:
        link.close()
        session.close()


def hostile_payloads(n: int, kind: str, last_seq: int, rng: random.Random):
    """n malformed or hostile payloads for master/servo (kind 'servo') or master/command."""
    now = time.time()
    good = ({"v": 1, "seq": 0, "stamp": now, "mode": "handle", "value": 0.015, "motion_compensation": False}
            if kind == "servo" else {"v": 1, "seq": 0, "stamp": now, "command": "enable"})
    makers = [
        lambda i: bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64))),
        lambda i: json.dumps(good)[: rng.randint(1, 30)].encode(),
        lambda i: json.dumps(good | {"seq": last_seq + 10 + i}).replace(str(good.get("value", 0.015)), "NaN").encode()
        if kind == "servo" else json.dumps(good | {"seq": "x"}).encode(),
        lambda i: json.dumps(good | {"seq": last_seq + 10 + i, "stamp": time.time() - 5.0}).encode(),   # stale
        lambda i: json.dumps(good | {"seq": last_seq + 10 + i, "stamp": time.time() + 5.0}).encode(),   # future
        lambda i: json.dumps(good | {"seq": max(last_seq - i % 5, 0), "stamp": time.time()}).encode(),  # replay
        lambda i: json.dumps(good | {"seq": last_seq + 10 + i, "v": 99}).encode(),
        lambda i: json.dumps(good | {"seq": last_seq + 10 + i, "evil": [1] * 10}).encode(),
        lambda i: json.dumps(good | {"seq": last_seq + 10 + i, ("value" if kind == "servo" else "command"):
                                     (1e308 if kind == "servo" else "selfdestruct")}).encode(),
        lambda i: b'{"v":1,"seq":' + str(last_seq + 10 + i).encode() + b',"stamp":1e999}',
        lambda i: b"[" * 3000 + b"]" * 3000,
        lambda i: json.dumps([good]).encode(),
    ]
    return [makers[i % len(makers)](i) for i in range(n)]


def test_ten_thousand_hostile_messages_per_key_are_counted_reported_and_never_acted_on(slave):
    events = []
    session, link = master(slave.endpoint)
    try:
        link_events = link.events
        link.events = type(link_events)(maxlen=100_000)
        link.acquire()  # the slave acts only on its lease holder's messages
        servo = link.send_servo("hold", 0.0, False)          # legit: sets the last accepted sequence numbers
        cmd = link.send_command("disable")
        time.sleep(0.3)
        b0 = measured(link)
        time.sleep(1.0)
        m0 = measured(link)
        base_rate = (m0["seq"] - b0["seq"]) / (m0["stamp"] - b0["stamp"])
        base_rejected, base_events = m0["rejected"], link.stats.events
        rng = random.Random(1)
        n = 10_000
        seen = []
        batch = 500  # made just before sending, so stamps are fresh where they should be
        for start in range(0, n, batch):
            servo_batch = hostile_payloads(batch, "servo", servo["seq"], rng)
            command_batch = hostile_payloads(batch, "command", cmd["seq"], rng)
            for i in range(batch):
                link.send_raw("master/servo", servo_batch[i])
                link.send_raw("master/command", command_batch[i])
            seen.append(measured(link))
            time.sleep(0.1)  # paced: ~5 times the servo rate on each key, for ~2-4 s
        done = wait_for(lambda: measured(link)["rejected"] >= base_rejected + 2 * n, 60.0, 0.05)
        time.sleep(0.5)
        m1 = measured(link)
        assert done and m1["rejected"] == base_rejected + 2 * n
        # reported, each one (a tick's rejections travel as one event with their count and reasons)
        rejected_events = [e for e in list(link.events) if e["kind"] == "rejected"]
        assert sum(e.get("count", 1) for e in rejected_events) == 2 * n
        assert sum(sum(e["reasons"].values()) for e in rejected_events) == 2 * n
        reasons = " ".join(k for e in rejected_events for k in e["reasons"])
        for why in ("malformed", "non_finite", "stale", "future", "out_of_order", "version", "schema"):
            assert why in reasons
        # acted on none: still disabled, no fault (no e-stop/enable got through), handle unmoved
        for m in [*seen, m1]:
            assert m["enabled"] is False and m["faults"] == []
            assert m["handle_setpoint"] == pytest.approx(m0["handle_setpoint"], abs=1e-9)
        assert m1["servo_received"] == m0["servo_received"]  # no hostile target reached the core
        # kept its rate: measured seq advances at the loop rate on the slave's clock, during the flood
        # as before it (a ratio within one run: the machine is shared). Every hostile message is
        # decoded and judged in Python on Zenoh's threads, beside the loop in the same process: on
        # two cores, with this test's own sender on them too, the flood costs the loop up to about
        # a fifth of its ticks (0.79-0.9 measured); it must never stall it
        rate = (m1["seq"] - m0["seq"]) / (m1["stamp"] - m0["stamp"])
        assert rate > 0.7 * base_rate
    finally:
        link.close()
        session.close()


def test_link_cut_puts_the_slave_in_safe_hold_within_watchdog_plus_50ms(slave):
    pport = free_port()
    with LinkProxy(f"127.0.0.1:{pport}", f"127.0.0.1:{slave.port}", "tcp") as proxy:
        session, link = master(f"tcp/127.0.0.1:{pport}")
        observer_s, observer = master(slave.endpoint)  # a direct, read-only view of the slave
        hold_at = []

        def watch(channel, t_ns, payload):
            if channel == "slave/measured":
                m = json.loads(payload)
                if not hold_at and ("watchdog" in m["faults"] or "master_lost" in m["faults"]):
                    hold_at.append(m)
        observer.on_message = watch
        try:
            link.send_command("enable")
            stream(link, 1.0, "handle", 3.0 * MM)
            assert measured(observer)["mode"] == "handle" and not hold_at
            t_cut = time.time()
            proxy.cut()
            assert wait_for(lambda: hold_at, 2.0)
            m = hold_at[0]
            assert m["mode"] == "hold"
            assert m["stamp"] - t_cut <= 0.1 + 0.05
            # the handle stays where it was (safe hold), it does not run away
            time.sleep(0.3)
            assert measured(observer)["handle_setpoint"] == pytest.approx(m["handle_setpoint"], abs=0.05 * MM)
        finally:
            for l, s in ((link, session), (observer, observer_s)):
                l.close()
                s.close()


def test_lost_lease_renewals_on_a_udp_link_do_not_run_the_lease_out():
    """Two lease renewals in a row lost on a UDP link (30 ms each way): the master asks again
    within a few round trips, so its 1 s lease never runs out and no target is refused."""
    port, pport = free_port(2), free_port(2)
    with SlaveProc(f"udp/127.0.0.1:{port}") as slave, \
            ProxyProc(f"127.0.0.1:{pport}", f"127.0.0.1:{port}", "udp", delay=0.03, jitter=0.01, seed=5) as proxy:
        session, link = master(f"udp/127.0.0.1:{pport}", wait=15.0)
        try:
            assert link.wait_command_acked(link.send_command("enable"), 5.0)
            stream(link, 0.3, "handle", 2.0 * MM)
            proxy.drop_next(b'"acquire"', 2)  # only lease requests say it
            stream(link, 2.0, "handle", 2.0 * MM)
            assert proxy.stats.dropped_match == 2
            m = measured(link)
            refused = [e for e in link.events if e["kind"] == "rejected"]
            assert m["enabled"] and m["faults"] == [] and m["rejected"] == 0 and not refused, (m["faults"], refused)
            assert link.lease_granted and link.lease_lost is None
        finally:
            link.close()
            session.close()


@pytest.mark.parametrize("proto", ["tcp", "udp"])
def test_session_works_through_30ms_jittery_lossy_link_stale_rejected_limits_hold(proto):
    port = free_port(2 if proto == "udp" else 1)
    pport = free_port(2 if proto == "udp" else 1)
    loss = 0.02 if proto == "udp" else 0.0
    with SlaveProc(f"{proto}/127.0.0.1:{port}") as slave, \
            ProxyProc(f"127.0.0.1:{pport}", f"127.0.0.1:{port}", proto, delay=0.03, jitter=0.01, seed=3) as proxy:
        session, link = master(f"{proto}/127.0.0.1:{pport}", wait=15.0)
        samples = []
        link.on_message = lambda ch, t, p: samples.append(json.loads(p)) if ch == "slave/measured" else None
        try:
            # the session comes up before the loss starts: Zenoh's UDP link resends nothing, not even
            # the declarations exchanged while a session opens, and a lost one leaves the session
            # deaf for good (docs/wire-contract.md); an established session must work through loss
            assert link.wait_command_acked(link.send_command("disable"), 5.0)
            stream(link, 0.2, "hold")
            proxy.set_impairment(loss=loss)
            stream(link, 0.2, "hold")
            link.send_command("enable")  # through the lossy link: sent again until answered
            # ramp the knob target to its 21 mm limit: the slave limits the speed
            stream(link, 2.0, "handle", lambda t: min(20.9 * MM * t / 1.0, 20.9 * MM))
            m = measured(link)
            assert m["enabled"] and m["faults"] == [], (m, [e for e in link.events if e["kind"] != "mode"])
            # targets past the limit are refused (and counted); the handle never goes past 21 mm
            before = m["rejected"]
            stream(link, 0.5, "handle", lambda t: 25.0 * MM if int(t * 200) % 2 else 20.9 * MM)
            m = measured(link)
            assert m["faults"] == [] and m["rejected"] - before >= 20, [e for e in link.events if e["kind"] != "mode"]
            assert m["handle_setpoint"] == pytest.approx(20.9 * MM, abs=0.3 * MM)
            assert 0.0 <= max(s["handle_setpoint"] for s in samples) <= 21.0 * MM + 1e-9
            pts = [(s["stamp"], s["handle_setpoint"]) for s in samples[::50]]  # ~0.1 s apart
            speeds = [abs(b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(pts, pts[1:]) if b[0] - a[0] > 0.02]
            assert speeds and max(speeds) <= 20.0 * MM * 1.1
            # stale targets (sent 0.5 s ago) are rejected and not acted upon
            before = measured(link)["rejected"]
            for i in range(20):
                msg = {"v": 1, "seq": link._seq._next["servo"] + 1000 + i, "stamp": time.time() - 0.5,
                       "mode": "handle", "value": 0.0, "motion_compensation": False}
                link.send_raw("master/servo", json.dumps(msg).encode())
                link.send_servo("handle", 20.9 * MM, False)
                time.sleep(0.005)
            stream(link, 0.5, "handle", 20.9 * MM)
            m = measured(link)
            stale = [e for e in link.events if "stale" in e["reason"]]
            assert m["rejected"] - before >= 20 * (1 - 3 * loss) and stale
            assert m["handle_setpoint"] == pytest.approx(20.9 * MM, abs=0.3 * MM)
            assert m["faults"] == []
            if proto == "udp":
                assert proxy.stats.dropped_loss > 0
        finally:
            link.close()
            session.close()


def test_a_command_lost_on_the_link_is_resent_until_answered_and_acts_once():
    """Zenoh over UDP is best effort: a command dropped on the way is sent again (same seq)
    until the slave's ``command_seq`` answers it; a refused command is answered too (no resend
    storm); a command nobody answers is given up and counted."""
    port, pport = free_port(2), free_port(2)
    with SlaveProc(f"udp/127.0.0.1:{port}") as slave, \
            LinkProxy(f"127.0.0.1:{pport}", f"127.0.0.1:{port}", "udp") as proxy:
        session, link = master(f"udp/127.0.0.1:{pport}", wait=15.0)
        try:
            link.acquire()
            proxy.cut()  # the first copy of the command is dropped for certain
            msg = link.send_command("enable")
            time.sleep(0.05)
            proxy.restore()
            assert link.wait_command_acked(msg, 3.0)
            assert proxy.stats.dropped_cut > 0 and link.stats.commands_resent >= 1
            assert wait_for(lambda: measured(link)["enabled"], 2.0, 0.02)
            enabled_events = [e for e in link.events if e["kind"] == "command" and e["reason"] == "enabled"]
            assert len(enabled_events) == 1, enabled_events  # acted on once
            # refused (e-stop latched): answered by the refusal, not resent
            stop = link.send_command("estop")
            assert link.wait_command_acked(stop, 3.0)
            resent = link.stats.commands_resent
            refused = link.send_command("enable")
            assert link.wait_command_acked(refused, 3.0)
            time.sleep(0.3)
            assert link.stats.commands_resent == resent
            assert measured(link)["enabled"] is False and measured(link)["faults"]
            # no answer at all: given up after COMMAND_ACK_TIMEOUT_S and counted
            from master.link import COMMAND_ACK_TIMEOUT_S
            proxy.cut()
            lost = link.send_command("reset")
            assert not link.wait_command_acked(lost, COMMAND_ACK_TIMEOUT_S + 0.5)
            assert wait_for(lambda: link.stats.commands_unacknowledged == 1, 1.0, 0.02)
            proxy.restore()
        finally:
            link.close()
            session.close()


def test_measured_messages_lost_on_the_link_are_fetched_from_the_slave_history():
    """A gap in ``slave/measured`` (UDP, the link cut for 40 ms) is filled from the slave's
    ``slave/measured_history``: counted as recovered, not lost, and logged in sequence."""
    port, pport = free_port(2), free_port(2)
    with SlaveProc(f"udp/127.0.0.1:{port}") as slave, \
            LinkProxy(f"127.0.0.1:{pport}", f"127.0.0.1:{port}", "udp") as proxy:
        session, link = master(f"udp/127.0.0.1:{pport}", wait=15.0)
        log = []
        link.on_message = lambda ch, ns, p: log.append((ns, json.loads(p)["seq"])) if ch == "slave/measured" else None
        try:
            time.sleep(0.5)
            proxy.cut()
            time.sleep(0.04)
            proxy.restore()
            time.sleep(0.5)
            assert link.wait_recovered(3.0)
            assert proxy.stats.dropped_cut > 0
            assert link.stats.measured_recovered >= 10, link.stats
            assert link.stats.measured_gaps == 0, link.stats
            seqs = [seq for _, seq in sorted(log)]
            assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # in sequence, none missing
            # a selector without its range is answered with an error, not the whole history
            replies = list(session.get(link.keys.measured_history, timeout=2.0))
            assert replies and all(r.err is not None for r in replies)
        finally:
            link.close()
            session.close()


def test_hardware_composition_drives_the_emulated_bench(tmp_path):
    """``catheter-slave`` with device options: Zaber binary stage on a pty and Net F/T over UDP,
    both served by ``catheter-sim bench``; the master's target moves the emulated stage."""
    import signal
    import subprocess
    import sys
    bench = subprocess.Popen([sys.executable, "-m", "sim.cli", "bench", "--json"], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True)
    try:
        devices = json.loads(bench.stdout.readline())
    except ValueError:
        bench.kill()
        raise
    port = free_port()
    cmd = [sys.executable, "-m", "slave.cli", "run", "--zaber-binary", devices["zaber_binary"], "--netft",
           devices["netft"], "--listen", f"tcp/127.0.0.1:{port}", "--duration", "60"]
    slave_proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = json.loads(slave_proc.stdout.readline())
        assert ready["sim"] is False
        session, link = master(f"tcp/127.0.0.1:{port}")
        try:
            link.send_command("enable")
            stream(link, 2.0, "handle", 4.0 * MM)
            m = measured(link)
            assert m["enabled"] and m["faults"] == [] and m["handle"] == pytest.approx(4.0 * MM, abs=0.1 * MM)
            assert m["force_measured"] is not None  # the Net F/T stream arrives
        finally:
            link.close()
            session.close()
    finally:
        slave_proc.terminate()
        slave_proc.wait(timeout=10)
        bench.send_signal(signal.SIGTERM)
        bench.wait(timeout=10)
