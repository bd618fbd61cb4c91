"""The master drops and counts what it must not trust on ``slave/*``: other publishers,
malformed messages, out-of-order ones; a burst of invalid feedback is rendered as stale.

Unit checks of :class:`master.inbound.InboundGuard`, then a real session: a simulated slave
and ``catheter-master console`` as clients of a router (no TLS), a rogue client flooding the
four ``slave/*`` channels with 10⁴ malformed and well-formed foreign messages."""
import json
import os
import subprocess
import sys
import threading
import time

import pytest

from master.inbound import InboundGuard
from shared.contract.keys import Keys
from shared.contract.messages import Rejected
from tests._teleop import RouterProc, SlaveProc, free_port, wait_for

SLAVE, OTHER = "a" * 32, "b" * 32


def _fb(seq, force=0.1):
    return json.dumps({"v": 1, "seq": seq, "stamp": time.time(), "force": force, "band": "safe"}).encode()


class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def test_guard_admits_only_the_followed_session_in_order_and_counts_the_rest():
    g = InboundGuard()
    with pytest.raises(Rejected, match="no_slave"):
        g.check("slave/feedback", SLAVE, _fb(0))  # overtook its token: dropped, and forgiven below
    with pytest.raises(Rejected, match="no_slave"):
        g.check("slave/feedback", OTHER, _fb(0))  # counted once the followed slave is known
    g.token(SLAVE, True)
    g.token(OTHER, True)  # a second session claims the catheter: the first one stays followed
    assert g.followed == SLAVE and g.sessions_seen == [SLAVE, OTHER]
    assert g.check("slave/feedback", SLAVE, _fb(1))["seq"] == 1
    for zid, payload, reason in ((OTHER, _fb(2), "foreign_publisher"), (None, _fb(2), "unattributed"),
                                 (SLAVE, _fb(1), "out_of_order"), (SLAVE, b"{not json", "malformed"),
                                 (SLAVE, _fb(3, force=float("nan")).replace(b"NaN", b"1e999"), "non_finite"),
                                 (SLAVE, b'{"v": 1, "seq": 4, "stamp": 1, "force": "x", "band": null}', "schema")):
        with pytest.raises(Rejected, match=reason):
            g.check("slave/feedback", zid, payload)
    with pytest.raises(Rejected, match="unknown_channel"):
        g.check("slave/bogus", SLAVE, _fb(5))
    assert g.check("slave/feedback", SLAVE, _fb(5))["seq"] == 5  # a rejection changed no state
    assert g.rejected == {"slave/feedback": {"no_slave": 1, "foreign_publisher": 1, "unattributed": 1,
                                             "out_of_order": 1, "malformed": 1, "non_finite": 1, "schema": 1},
                          "slave/bogus": {"unknown_channel": 1}}
    assert sorted(g.drain()) == sorted((c, r, n) for c, rs in g.rejected.items() for r, n in rs.items())
    assert g.drain() == []
    g.token(SLAVE, False)  # the slave went away; the other session is followed now, from its own numbers
    assert g.followed == OTHER and g.check("slave/feedback", OTHER, _fb(0))["seq"] == 0


def test_a_burst_of_invalid_feedback_from_the_followed_slave_marks_feedback_suspect():
    clock = Clock()
    g = InboundGuard(clock=clock, burst_count=3, burst_window=0.5, hold=0.5)
    g.token(SLAVE, True)
    for k in range(2):
        clock.t = k * 0.1
        with pytest.raises(Rejected):
            g.check("slave/feedback", SLAVE, b"garbage")
    assert not g.feedback_suspect()  # two are not a burst
    for _ in range(5):  # foreign garbage is dropped, and is no reason to doubt the slave's stream
        with pytest.raises(Rejected):
            g.check("slave/feedback", OTHER, b"garbage")
    assert not g.feedback_suspect()
    clock.t = 0.3
    with pytest.raises(Rejected):
        g.check("slave/feedback", SLAVE, b"garbage")
    assert g.feedback_suspect()
    clock.t = 0.79
    assert g.feedback_suspect()
    clock.t = 0.81
    assert not g.feedback_suspect()
    assert g.check("slave/feedback", SLAVE, _fb(10))["seq"] == 10
    with pytest.raises(Rejected, match="out_of_order"):  # one step back is a second writer: at once
        g.check("slave/feedback", SLAVE, _fb(9))
    assert g.feedback_suspect()


# ------------------------------------------------------------------ a real session under a flood
N_FLOOD = 10_000
SESSION_S = 7.0


def _flood(endpoint: str, keys: Keys, n: int, seconds: float, counts: dict) -> None:
    """A rogue client: n messages over ``seconds`` on the four slave channels, a quarter of them
    malformed, the rest well formed (a large force, a fault, a shape) but from its own session."""
    import zenoh

    from shared.contract.transport import TransportOptions, open_session
    s = open_session(TransportOptions(mode="client", connect=(endpoint,)))
    try:
        master_seen = threading.Event()  # flood while the master's session runs
        watch = s.liveliness().declare_subscriber(keys.alive_master, lambda sample: master_seen.set(), history=True)
        master_seen.wait(30.0)
        watch.undeclare()
        counts["start"] = time.monotonic()
        counts["wall_start"] = time.time()
        token = s.liveliness().declare_token(keys.alive_slave_session(str(s.zid())))  # claims the catheter too
        pubs = {ch: s.declare_publisher(f"{keys.prefix}/{ch}", congestion_control=zenoh.CongestionControl.BLOCK)
                for ch in ("slave/feedback", "slave/measured", "slave/event", "slave/shape")}
        good = {
            "slave/feedback": {"force": 1.2345, "band": "excessive", "contact": True},
            "slave/measured": {"mode": "force", "handle": 0.02, "handle_setpoint": 0.02, "tip": [0.05, 0.01, 1.0],
                               "force_estimate": 1.2345, "force_measured": 1.2345, "band": "excessive",
                               "contact": True, "faults": [], "rejected": 0},
            "slave/event": {"kind": "fault", "reason": "rogue"},
            "slave/shape": {"points": [[0.0, 0.0], [0.05, 0.01]]},
        }
        bad = [b"{", b"\xff\xfe", b'{"v": 1, "seq": 1, "stamp": 1, "force": NaN, "band": "safe"}', b"[]"]
        channels = list(pubs)
        t0 = time.monotonic()
        for k in range(n):
            ch = channels[k % 4]
            if k % 4 == 3 or (k // 4) % 4 == 0:
                payload = bad[(k // 4) % len(bad)]
            else:
                payload = json.dumps({"v": 1, "seq": 10**9 + k, "stamp": time.time(), **good[ch]}).encode()
            # half of them name their publisher (Zenoh source info), half do not
            if (k // 4) % 2:
                pubs[ch].put(payload, source_info=zenoh.SourceInfo(pubs[ch].id, k))
            else:
                pubs[ch].put(payload)
            counts[ch] = counts.get(ch, 0) + 1
            if k % 100 == 99:
                rest = t0 + seconds * (k + 1) / n - time.monotonic()
                if rest > 0:
                    time.sleep(rest)
        counts["end"] = time.monotonic()
        counts["wall_end"] = time.time()
        time.sleep(0.5)
        token.undeclare()
    finally:
        s.close()


def test_a_rogue_flooding_slave_keys_through_a_router_changes_nothing_and_is_counted(tmp_path):
    router = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys()
    script = tmp_path / "s.toml"
    script.write_text(f'end = {SESSION_S}\n[[step]]\nat = 0.0\ncommand = "enable"\n'
                      '[[step]]\nat = 0.1\nmode = "handle"\nvalue_mm = 3.0\n')
    log = tmp_path / "s.mcap"
    with RouterProc(router), SlaveProc(None, "--mode", "client", "--connect", router) as slave:
        counts: dict = {}
        rogue = threading.Thread(target=_flood, args=(router, keys, N_FLOOD, 2.5, counts))
        rogue.start()
        out = subprocess.run([sys.executable, "-m", "master.cli", "console", "--mode", "client", "--connect", router,
                              "--script", str(script), "--no-console", "--json", "--rate", "250", "--log", str(log)],
                             capture_output=True, text=True, timeout=90, cwd=os.getcwd())
        t_master_end = time.monotonic()
        rogue.join()
    assert out.returncode == 0, out.stderr[-2000:]
    assert counts["end"] < t_master_end - 0.3, "the flood outlasted the session (machine too slow)"
    times = {k: counts.pop(k) for k in ("start", "end", "wall_start", "wall_end")}
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    rejected = summary["inbound_rejected"]
    # every rogue message was dropped and counted, by channel and reason (its session is not the slave's)
    assert {ch: sum(r.values()) for ch, r in rejected.items()} == counts
    assert sum(counts.values()) == N_FLOOD
    for ch, reasons in rejected.items():
        assert set(reasons) == {"foreign_publisher", "unattributed"}, (ch, reasons)
        assert reasons["unattributed"] == counts[ch] // 2
    assert len(summary["slave_sessions"]) == 2 and summary["slave_sessions"][0] == slave.ready["zid"]
    # the operator's feedback never saw the rogue's force, nor was it zeroed as suspect
    assert summary["feedback_suspect_steps"] == 0 and summary["warnings"] == []
    from master.session_log import read_session
    msgs = read_session(log)
    assert msgs["slave/feedback"] and all(m["force"] != 1.2345 for m in msgs["slave/feedback"])
    assert all(m.get("force_measured") != 1.2345 and m["seq"] < 10**9 for m in msgs["slave/measured"])
    assert not any(e.get("reason") == "rogue" for e in msgs.get("slave/event", []))
    seqs = [m["seq"] for m in msgs["slave/feedback"]]
    assert seqs == sorted(seqs)
    # the log holds the rejections as events, their counts adding up to the summary's
    events = [e for e in msgs["master/event"] if e["kind"] == "inbound_rejected"]
    tally: dict = {}
    for e in events:
        tally.setdefault(e["channel"], {}).setdefault(e["reason"], 0)
        tally[e["channel"]][e["reason"]] += e["count"]
    assert tally == rejected
    # the session ran to its end at its rate and the slave did as told
    assert summary["commands"] == ["enable"]
    # no fault while flooded (a loaded machine may stall the stream at other times too: not the rogue's doing)
    faults = [e for e in msgs["slave/event"] if e["kind"] == "fault"
              and times["wall_start"] <= e["_log_time"] <= times["wall_end"] + 0.3]
    assert not faults, [(e["reason"], e["_log_time"] - times["wall_start"]) for e in faults]
    assert abs(summary["final"]["handle_mm"] - 3.0) < 0.2
    # the master's loop kept its rate during the flood: its servo stream (sent times in its log)
    # as dense while flooded as outside the flood, a ratio within one run (the machine is shared)
    sent = [m["_log_time"] for m in msgs["master/servo"]]
    t_first, t_last = sent[0], sent[-1]
    inside = sum(1 for t in sent if times["wall_start"] <= t < times["wall_end"])
    outside = len(sent) - inside
    rate_in = inside / (times["wall_end"] - times["wall_start"])
    rate_out = outside / ((t_last - t_first) - (times["wall_end"] - times["wall_start"]))
    assert rate_in >= 0.8 * rate_out, (rate_in, rate_out)
    print(json.dumps({"flood_s": times["end"] - times["start"], "servo_rate_in_flood_hz": rate_in,
                      "servo_rate_outside_hz": rate_out,
                      **{k: summary[k] for k in ("servo_sent", "steps", "overruns", "measured_received", "measured_gaps",
                                                 "rtt_p50_us", "inbound_rejected")}}))


class RecordingDevice:
    """An input device that commands nothing and records the feedback cues it is given."""

    finished = False

    def __init__(self):
        self.cues = []

    def poll(self, now):
        return []

    def feedback(self, cue):
        self.cues.append((time.monotonic(), cue))

    def close(self):
        pass


def test_invalid_feedback_from_the_followed_slave_is_rendered_as_stale_never_as_a_force():
    """A slave session (here a stand-in on real Zenoh: its session token, source info on every
    sample) sends good feedback, then a burst of corrupt feedback, then good again."""
    import zenoh

    from master.app import MasterApp
    from master.link import MasterLink
    from shared.contract.transport import TransportOptions, open_session
    ep = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys()
    slave = open_session(TransportOptions(listen=(ep,)))
    # its session token only: without the contract's alive/slave the console asks no lease
    # (nobody here would answer), the feedback path is the same
    tokens = [slave.liveliness().declare_token(keys.alive_slave_session(str(slave.zid())))]
    pub = slave.declare_publisher(keys.feedback)
    phases = []  # (monotonic start, phase name)

    def run_slave():
        seq = 0
        for name, seconds in (("good", 0.6), ("corrupt", 0.3), ("good_again", 1.0)):
            phases.append((time.monotonic(), name))
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                seq += 1
                payload = _fb(seq, force=0.2) if name != "corrupt" else b'{"v": 1, "seq": %d, "force": "0.9"}' % seq
                pub.put(payload, source_info=zenoh.SourceInfo(pub.id, seq))
                time.sleep(0.005)
    session = open_session(TransportOptions(connect=(ep,)))
    link = MasterLink(session, keys)
    device = RecordingDevice()
    app = MasterApp(link, device, rate_hz=200.0)
    try:
        assert wait_for(lambda: link.inbound.followed == str(slave.zid()), 5.0)
        t = threading.Thread(target=run_slave)
        t.start()
        t0 = time.monotonic()
        while t.is_alive():
            app.step(time.monotonic() - t0)
            time.sleep(0.005)
        t.join()
    finally:
        link.close()
        session.close()
        for tok in tokens:
            tok.undeclare()
        slave.close()
    start = dict((n, t) for t, n in phases)

    def cues(a, b):
        return [c for t, c in device.cues if a <= t < b]
    good = cues(start["good"] + 0.2, start["corrupt"])
    fresh = [c for c in good if not c.stale]  # (a loaded machine may stall a message past 0.2 s)
    assert len(fresh) >= 0.5 * len(good) and all(c.force == pytest.approx(0.2) for c in fresh)
    # once the burst is seen (3 invalid within 0.5 s) the feedback is zero, and stays so for 0.5 s
    burst = cues(start["corrupt"] + 0.1, start["good_again"] + 0.4)
    assert burst and all(c.stale and c.force == 0.0 and c.command == 0.0 for c in burst)
    assert all(c.force != 0.9 for _, c in device.cues)
    assert app.stats.feedback_suspect_steps > 0
    assert [w for _, w in app.stats.warnings] == ["invalid slave/feedback burst: force feedback zeroed"]
    assert link.inbound.rejected["slave/feedback"]["schema"] > 10
    after = [c for c in cues(start["good_again"] + 0.7, start["good_again"] + 1.0) if not c.stale]
    assert after and all(c.force == pytest.approx(0.2) for c in after)


def test_console_shows_the_rejections_and_the_suspect_feedback_warning():
    from master.console import render_screen
    from master.operator import OperatorState
    lines = render_screen(OperatorState(), {}, None, True,
                          inbound={"slave/feedback": {"foreign_publisher": 7, "schema": 2}, "slave/shape": {"unattributed": 1}},
                          feedback_suspect=True)
    text = "\n".join(lines)
    assert "inbound rejected 10: slave/feedback 9 (foreign_publisher 7, schema 2); slave/shape 1 (unattributed 1)" in text
    assert "force feedback zeroed" in text
    assert "inbound rejected 0" in "\n".join(render_screen(OperatorState(), {}, None, True, inbound={}))


def test_a_forger_copying_the_slaves_source_id_gets_no_lasting_force_only_zeroed_feedback_and_a_warning():
    """Without access control nothing proves who published: a rogue copies the source id from
    the slave's own samples and sends a false force with sequence numbers just above the
    slave's. Its first messages pass, but then the slave's own fail the sequence check: a burst,
    so the operator's feedback is zeroed with a warning within a few steps, counted, and comes
    back once the slave's numbers pass the forger's. (Access control keeps such a rogue out:
    tests/test_acl.py.)"""
    import zenoh

    from master.app import MasterApp
    from master.link import MasterLink
    from shared.contract.transport import TransportOptions, open_session
    router = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys()
    with RouterProc(router), SlaveProc(None, "--mode", "client", "--connect", router):
        session = open_session(TransportOptions(mode="client", connect=(router,)))
        link = MasterLink(session, keys)
        device = RecordingDevice()
        app = MasterApp(link, device, rate_hz=250.0)
        rogue = open_session(TransportOptions(mode="client", connect=(router,)))
        seen = []
        sub = rogue.declare_subscriber(keys.feedback, lambda s: seen.append((s.source_info.source_id,
                                                                              json.loads(s.payload.to_bytes())["seq"])))
        pub = rogue.declare_publisher(keys.feedback)
        forged = []

        def forge():
            assert wait_for(lambda: len(seen) > 10, 10.0)
            gid, seq = seen[-1]
            t_end = time.monotonic() + 0.5
            k = 0
            while time.monotonic() < t_end:
                k += 1
                body = {"v": 1, "seq": seq + 1 + k, "stamp": time.time(), "force": 1.2345, "band": "excessive"}
                pub.put(json.dumps(body).encode(), source_info=zenoh.SourceInfo(gid, 10**6 + k))
                forged.append(k)
                time.sleep(0.001)
        try:
            assert wait_for(lambda: "feedback" in link.latest, 10.0)
            t = threading.Thread(target=forge)
            t0 = time.monotonic()
            t.start()
            while t.is_alive() or time.monotonic() - t0 < 2.0:
                app.step(time.monotonic() - t0)
                time.sleep(0.004)
            t.join()
            recovered = wait_for(lambda: (app.step(time.monotonic() - t0), not link.feedback_suspect())[1], 10.0, 0.004)
            for _ in range(50):
                app.step(time.monotonic() - t0)
                time.sleep(0.004)
        finally:
            sub.undeclare()
            rogue.close()
            link.close()
            session.close()
    false_steps = sum(1 for _, c in device.cues if c.force == pytest.approx(1.2345))
    assert forged and false_steps <= 10, false_steps  # 40 ms at 250 Hz, on a loaded machine
    assert app.stats.feedback_suspect_steps > 20 and app.stats.warnings
    assert link.inbound.rejected["slave/feedback"]["out_of_order"] > 20
    assert recovered and not device.cues[-1][1].stale and device.cues[-1][1].force != pytest.approx(1.2345)
    print(json.dumps({"forged": len(forged), "false_force_steps": false_steps,
                      "suspect_steps": app.stats.feedback_suspect_steps,
                      "rejected": link.inbound.rejected}))
