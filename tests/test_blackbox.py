"""The slave's black box: a ``catheter-slave run --record DIR`` killed with SIGKILL leaves an MCAP
log that the ``mcap`` library reads back, with the states up to the last flush and every target
received (accepted or rejected, with the reason). Plus the writer's own truncation guarantee."""
import json
import signal
import time

import pytest
from mcap.reader import NonSeekingReader

from shared.contract.messages import encode
from shared.mcaplog import McapLog, iter_log
from slave.blackbox import read_blackbox
from tests._teleop import SlaveProc, free_port, master, measured, wait_for

MM = 1e-3


def test_a_log_cut_anywhere_reads_back_up_to_its_last_flush(tmp_path):
    path = tmp_path / "x.mcap"
    log = McapLog(path)
    cid = log.channel("catheter/cath0/t", "catheter.test", '{"type": "object"}')
    flushed_at = []
    for i in range(400):
        log.add_wire(cid, 10**9 + i, json.dumps({"v": 1, "seq": i, "stamp": 1.0 + i}).encode())
        if i % 50 == 49:
            log.flush()
            flushed_at.append((path.stat().st_size, i + 1))
    data = path.read_bytes()  # never closed: no summary, like a killed writer's file
    for size, complete in flushed_at:
        for cut in (size, size + 1, size + 37):
            cut_path = tmp_path / f"cut{cut}.mcap"
            cut_path.write_bytes(data[:cut])
            got = [json.loads(p)["seq"] for _, _, p in iter_log(cut_path)]
            assert got == list(range(complete)), cut  # whatever follows a flush is one chunk, whole or lost
    # the mcap library's own streaming reader agrees up to the cut
    cut_path = tmp_path / "plain.mcap"
    cut_path.write_bytes(data[:flushed_at[3][0]])
    with open(cut_path, "rb") as f:
        n = 0
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += 1
        except Exception:
            pass
    assert n == flushed_at[3][1]
    log.close()


def test_sigkilled_slave_leaves_19s_of_states_and_every_target_with_its_verdict(tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    slave = SlaveProc(ep, "--record", str(tmp_path), "--record-decimate", "2")
    try:
        session, link = master(ep)
        sent = []  # (seq, should be accepted, send time)
        try:
            link.acquire()
            link.send_command("enable")
            t0 = time.monotonic()
            k = 0
            hostile_times = []  # send times of the hostile payloads
            while time.monotonic() - t0 < 20.0:
                bad = k % 10 == 9  # beyond the knob's travel: the slave's core refuses it
                # sent reliably (the servo stream drops under congestion): what is sent is received
                msg = link._seq.stamp("servo", {"mode": "handle", "value": 25.0 * MM if bad else 3.0 * MM,
                                                "motion_compensation": False, "lease": link.holder})
                link.send_raw("master/servo", encode("servo", msg))
                sent.append((msg["seq"], not bad, time.monotonic()))
                if k % 500 == 250:  # hostile payloads among them
                    link.send_raw("master/servo", b'{"v":1,"seq":1,"stamp":1e999}')
                    hostile_times.append(time.monotonic())
                k += 1
                time.sleep(0.005)
            assert measured(link)["enabled"]  # (a watchdog fault on a loaded machine would not matter here)
            t_kill = time.monotonic()
            slave.proc.send_signal(signal.SIGKILL)
            slave.proc.wait(timeout=10)
        finally:
            link.close()
            session.close()
    finally:
        slave.stop()
    assert slave.proc.returncode == -signal.SIGKILL
    path = slave.ready["record"]
    log = read_blackbox(path)
    states = log["slave/measured"]
    span = states[-1]["_log_time"] - states[0]["_log_time"]
    assert span >= 19.0, span
    seqs = [s["seq"] for s in states]
    assert all(b - a == 2 for a, b in zip(seqs, seqs[1:]))  # decimated by 2, nothing missing in between
    inputs = [i for i in log["blackbox/input"] if i["channel"] == "master/servo"]
    verdicts = {}
    hostile = 0
    for i in inputs:
        if "1e999" in i["payload"]:  # kept as received
            hostile += 1
            assert not i["accepted"] and "non_finite" in i["reason"]
        else:
            verdicts[json.loads(i["payload"])["seq"]] = i
    hostile_due = sum(t <= t_kill - 1.0 for t in hostile_times)  # at most the last second may be lost
    assert hostile_due >= 3 and hostile_due <= hostile <= len(hostile_times), (hostile, hostile_times, t_kill)
    due = [(seq, ok) for seq, ok, t in sent if t <= t_kill - 1.0]  # at most the last second may be lost
    assert len(due) > 1500
    missing = [(k, seq) for k, (seq, ok) in enumerate(due) if seq not in verdicts]
    assert not missing, (len(missing), missing[:5], len(due), len(verdicts))
    late = 0
    for seq, ok in due:
        rec = verdicts[seq]
        if "stale" in (rec["reason"] or ""):  # a loaded machine may deliver a target too late: refused, logged
            late += 1
            assert not rec["accepted"]
            continue
        assert rec["accepted"] is ok, rec
        if not ok:
            assert "handle 25.000 mm outside" in rec["reason"]
    assert late < 0.05 * len(due)
    commands = [i for i in log["blackbox/input"] if i["channel"] == "master/command"]
    assert commands[0]["accepted"] and json.loads(commands[0]["payload"])["command"] == "enable"
    config = log["blackbox/config"][0]
    assert config["config"]["limits"]["handle_max"] == pytest.approx(21.0 * MM)
    assert config["notes"]["id"] == "cath0" and config["notes"]["insecure"] is False
    events = log["slave/event"]
    assert any(e["kind"] == "lease" and "granted" in e["reason"] for e in events)
    assert any(e["kind"] == "command" and e["reason"] == "enabled" for e in events)
