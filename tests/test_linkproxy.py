"""The userspace link impairment (``sim.linkproxy``) in its own process, driven through its
``--control`` commands: a targeted loss drops just the datagrams that carry a pattern, in
order, and counts them; bad commands are refused with the reason and change nothing."""
import socket

import pytest

from sim.linkproxy import LinkProxy, control
from tests._teleop import ProxyProc, free_port


def _udp(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(2.0)
    return s


def test_a_targeted_loss_drops_only_the_next_datagrams_that_carry_the_pattern():
    target = _udp()
    pport = free_port(socket.SOCK_DGRAM)
    client = _udp()
    try:
        with ProxyProc(f"127.0.0.1:{pport}", "127.0.0.1:%d" % target.getsockname()[1], "udp", delay=0.005) as proxy:
            proxy.drop_next(b"LEASE", 2)
            sent = [b"a0", b"LEASE 1", b"a1", b"LEASE 2", b"LEASE 3", b"a2"]
            for d in sent:
                client.sendto(d, ("127.0.0.1", pport))
            got = [target.recvfrom(100)[0] for _ in range(4)]
            assert got == [b"a0", b"a1", b"LEASE 3", b"a2"]  # in order; only the next two with the pattern lost
            stats = proxy.stats
            assert stats.dropped_match == 2 and stats.forwarded == 4 and stats.dropped_loss == 0
    finally:
        client.close()
        target.close()


@pytest.mark.parametrize("line, error", [
    ("loss 1.5", "fraction"), ("loss nan", "finite"), ("jitter 50", "delay >= jitter"), ("delay -1", "delay >= jitter"),
    ("drop X -1", "count >= 0"), ("warp 3", "unknown command"), ("cut now", "unknown command"), ("", "empty"),
])
def test_bad_control_commands_are_refused_with_the_reason_and_change_nothing(line, error):
    proxy = LinkProxy(f"127.0.0.1:{free_port(socket.SOCK_DGRAM)}", "127.0.0.1:9", "udp", delay=0.03, jitter=0.01)
    try:
        answer = control(proxy, line)
        assert answer["ok"] is False and error in answer["error"]
        assert (proxy.delay, proxy.jitter, proxy.loss) == (0.03, 0.01, 0.0)
        assert control(proxy, "loss 0.02")["ok"] and proxy.loss == 0.02
    finally:
        proxy._server.close()


def test_loss_is_refused_on_tcp_which_resends():
    proxy = LinkProxy(f"127.0.0.1:{free_port()}", "127.0.0.1:9", "tcp")
    try:
        assert "UDP only" in control(proxy, "loss 0.1")["error"] and control(proxy, "loss 0")["ok"]
    finally:
        proxy._server.close()
