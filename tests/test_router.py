"""``catheter-router`` over real Zenoh on loopback: masters and slaves as clients of a router,
two routers linking two sites, and secure by default (refusal without TLS/authentication)."""
import subprocess
import sys

import pytest

from tests._teleop import RouterProc, SlaveProc, free_port, master, measured, stream, wait_for

MM = 1e-3


def _session_moves_the_slave(link, handle_mm: float) -> dict:
    link.send_command("enable")
    stream(link, 0.8, "handle", handle_mm * MM)
    assert wait_for(lambda: abs(measured(link).get("handle", 0.0) - handle_mm * MM) < 0.2 * MM, 2.0)
    return measured(link)


def test_master_and_slave_as_clients_of_one_router():
    r = f"tcp/127.0.0.1:{free_port()}"
    with RouterProc(r) as router, SlaveProc(None, "--mode", "client", "--connect", r) as slave:
        assert router.ready["listen"] == [r] and router.ready["insecure"] == []
        session, link = master(r, mode="client")
        try:
            assert link.slave_alive
            m = _session_moves_the_slave(link, 3.0)
            assert m["enabled"] and m["servo_received"] > 50
        finally:
            link.close()
            session.close()
    assert slave.stats["rejected"] == 0


def test_two_routers_link_two_sites():
    """Operator site: router A, master client. Catheter site: router B (connects to A), slave client."""
    ra, rb = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    with RouterProc(ra), RouterProc(rb, "--connect", ra), SlaveProc(None, "--mode", "client", "--connect", rb):
        session, link = master(ra, mode="client")
        try:
            assert link.slave_alive
            _session_moves_the_slave(link, 2.5)
        finally:
            link.close()
            session.close()


def _cli(*argv, timeout=60):
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("prog", [("-m", "slave.cli", "run", "--sim", "--calibration", "none"), ("-m", "router.cli")])
def test_non_loopback_endpoint_without_tls_or_authentication_is_refused(prog):
    port = free_port()
    out = _cli(*prog, "--listen", f"tcp/0.0.0.0:{port}", "--duration", "0.5")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "refusing" in lines[0] and "0.0.0.0" in lines[0] and "--insecure" in lines[0]
    assert "Traceback" not in out.stderr
    out = _cli(*prog, "--connect", "tcp/192.0.2.1:7447", "--duration", "0.5")  # never reached: refused first
    assert out.returncode == 2 and "connect tcp/192.0.2.1:7447" in out.stderr


def test_insecure_runs_and_says_so(tmp_path):
    """``--insecure`` on 0.0.0.0: the slave runs, warns on stderr, and a master (on loopback)
    gets the ``insecure`` event."""
    port = free_port()
    with SlaveProc(f"tcp/0.0.0.0:{port}", "--insecure") as slave:
        session, link = master(f"tcp/127.0.0.1:{port}")
        try:
            assert link.slave_alive
            assert wait_for(lambda: any(e.get("kind") == "insecure" for e in list(link.events)), 3.0)
            ev = next(e for e in list(link.events) if e.get("kind") == "insecure")
            assert "0.0.0.0" in ev["reason"] and link.slave_insecure == ev["reason"]
            from master.console import render_screen
            from master.operator import OperatorState
            screen = render_screen(OperatorState(), link.snapshot(), None, True, slave_insecure=link.slave_insecure)
            assert any(line.startswith("WARNING: the slave runs INSECURE") for line in screen)
        finally:
            link.close()
            session.close()
        slave.stop()
        assert "INSECURE" in slave.stderr
    out = _cli("-m", "router.cli", "--listen", f"tcp/0.0.0.0:{free_port()}", "--insecure", "--duration", "0.3")
    assert out.returncode == 0 and "INSECURE" in out.stderr


def test_loopback_and_authenticated_endpoints_are_not_refused(tmp_path):
    """Loopback needs nothing; a non-loopback listener with a user/password dictionary is accepted."""
    from shared.contract.exposure import exposure, is_loopback
    from shared.contract.transport import TransportOptions
    assert is_loopback("tcp/127.0.0.1:1") and is_loopback("tcp/[::1]:1") and is_loopback("tls/localhost:1")
    assert not is_loopback("tcp/0.0.0.0:1") and not is_loopback("tcp/[::]:1") and not is_loopback("tcp/lab-pc:1")
    users = tmp_path / "users.txt"
    users.write_text("slave:pw\n")
    assert exposure(TransportOptions(listen=("tcp/0.0.0.0:7447",), auth_dictionary=str(users))) == []
    assert exposure(TransportOptions(mode="client", connect=("tcp/10.0.0.1:7447",), user="s", password="p")) == []
    assert len(exposure(TransportOptions(listen=("tcp/0.0.0.0:7447",), connect=("tcp/10.0.0.1:1",)))) == 2
