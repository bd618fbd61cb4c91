"""Clock offset over the link: the lease exchange measures the master's clock minus the slave's,
and the slave judges a target's age on its own clock. With either side's clock 2 s off, a
scripted console session has nothing rejected, while targets genuinely 0.5 s old still are."""
import json
import time

import pytest

from master.clocksync import ClockFilter, ClockSample, clock_sample
from shared.contract.messages import encode
from slave.blackbox import read_blackbox
from slave.lease import offset_plausible
from tests._teleop import SlaveProc, console, free_port, master, measured, wait_for

MM = 1e-3
SCRIPT = """end = 2.0
[[step]]
at = 0.0
command = "enable"
[[step]]
at = 0.1
mode = "handle"
value_mm = 3.0
ramp_s = 0.5
"""


def test_clock_sample_against_a_known_offset_and_asymmetric_delays():
    # master clock = slave clock + 2.0; request takes 10 ms, reply 30 ms
    t0 = 100.0                       # master
    t1 = t0 - 2.0 + 0.010            # slave, on receipt (it answers at once)
    t3 = t1 + 2.0 + 0.030            # master
    s = clock_sample(t0, t1, t3)
    assert s.rtt == pytest.approx(0.040)
    assert s.offset == pytest.approx(2.0 + (0.030 - 0.010) / 2)  # off by half the asymmetry, no more
    assert clock_sample(t0, t0 - 2.0 + 0.02, t0 + 0.04).offset == pytest.approx(2.0)  # symmetric: exact
    f = ClockFilter(window=3)
    for rtt, off in ((0.05, 1.0), (0.01, 2.0), (0.03, 3.0)):
        f.add(ClockSample(off, rtt))
    assert f.best().offset == 2.0
    f.add(ClockSample(4.0, 0.04))
    f.add(ClockSample(5.0, 0.06))
    assert f.best().offset == 3.0  # the 10 ms sample has left the window of three
    with pytest.raises(ValueError):
        clock_sample(1.0, 0.0, 0.5)
    # the slave's check: an offset that would make a request arrive before it was sent is refused
    assert offset_plausible(t0=10.0, offset=2.0, received=8.01, tolerance=0.05)
    assert not offset_plausible(t0=10.0, offset=1.5, received=8.01, tolerance=0.05)


@pytest.mark.parametrize("side, skew", [("slave", 2.0), ("slave", -2.0), ("master", 2.0), ("master", -2.0)])
def test_skewed_clock_session_has_nothing_stale_and_old_targets_are_still_rejected(tmp_path, side, skew):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    slave_skew = skew if side == "slave" else 0.0
    master_skew = skew if side == "master" else 0.0
    script = tmp_path / "s.toml"
    script.write_text(SCRIPT)
    # max age 0.3 s: room for a loaded machine's stalls, yet a 2 s skew left uncorrected would have
    # every target refused, and a target 0.5 s old still is
    with SlaveProc(ep, "--clock-offset-s", str(slave_skew), "--record", str(tmp_path), "--max-age", "0.3") as slave:
        out = console("--connect", ep, "--script", str(script), "--no-console", "--json",
                      "--clock-offset-s", str(master_skew))
        assert out.returncode == 0, out.stderr
        summary = json.loads(out.stdout.splitlines()[-1])
        assert summary["slave_refused"] == {} and summary["servo_sent"] > 300
        assert summary["final"]["handle_mm"] == pytest.approx(3.0, abs=0.2)
        assert summary["clock_offset_s"] == pytest.approx(master_skew - slave_skew, abs=0.01)
        t_console_done = time.time() + slave_skew  # on the slave's clock

        # a master on the skewed side sends fresh targets and targets genuinely 0.5 s old
        session, link = master(ep, clock=lambda: time.time() + master_skew)
        try:
            link.acquire()
            link.send_command("reset")  # the console's leaving latched master_lost
            link.send_command("enable")
            base = measured(link)
            for i in range(20):
                link.send_servo("handle", 2.0 * MM, False)
                old = link._seq.stamp("servo", {"mode": "handle", "value": 0.0, "motion_compensation": False,
                                                "lease": link.holder})
                old["stamp"] -= 0.5
                link.send_raw("master/servo", encode("servo", old))
                time.sleep(0.01)
            assert wait_for(lambda: measured(link)["rejected"] >= base["rejected"] + 20, 3.0)
            m = measured(link)
            assert m["rejected"] == base["rejected"] + 20 and m["servo_received"] >= base["servo_received"] + 15
            assert m["clock_offset"] == pytest.approx(master_skew - slave_skew, abs=0.01)
            stale = sum(e["reasons"].get("master/servo stale", 0) for e in link.events if e["kind"] == "rejected")
            assert stale == 20
        finally:
            link.close()
            session.close()
    # the slave's black box agrees: during the console's session it rejected nothing
    box = read_blackbox(slave.ready["record"])
    during = [i for i in box["blackbox/input"] if i["t"] < t_console_done]
    assert len(during) > 300 and all(i["accepted"] for i in during)
    late = [i for i in box["blackbox/input"] if i["t"] >= t_console_done and not i["accepted"]]
    assert len(late) == 20 and all("stale" in i["reason"] for i in late)
