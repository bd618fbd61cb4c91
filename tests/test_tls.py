"""Mutual TLS and access control between separate processes over real Zenoh on loopback.

The slave listens on ``tls/localhost`` with a CA-signed certificate, requires client
certificates, and lets only the certificate named ``master`` publish on ``master/*``.
"""
import shutil
import time

import pytest

from shared.contract.devcerts import make_pki
from shared.contract.transport import TlsOptions, TransportOptions, open_session
from tests._teleop import SlaveProc, free_port, master, measured, stream, wait_for

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
MM = 1e-3


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    p = make_pki(d, names=("slave", "master", "rogue"))
    p["evil"] = make_pki(d / "evil", names=("master",), ca_name="evilca")["master"]  # right name, wrong CA
    return p


@pytest.fixture
def tls_slave(pki):
    port = free_port()
    s = SlaveProc(f"tls/localhost:{port}", "--tls-ca", pki["ca"]["cert"], "--tls-cert", pki["slave"]["cert"],
                  "--tls-key", pki["slave"]["key"], "--acl-master-cn", "master")
    s.endpoint = f"tls/localhost:{port}"
    yield s
    s.stop()


def tls(pki, name):
    return TlsOptions(pki["ca"]["cert"], pki[name]["cert"], pki[name]["key"])


def test_master_with_its_certificate_commands_the_slave(pki, tls_slave):
    session, link = master(tls_slave.endpoint, tls=tls(pki, "master"))
    try:
        assert link.slave_alive
        link.send_command("enable")
        stream(link, 1.0, "handle", 3.0 * MM)
        m = measured(link)
        assert m["enabled"] and m["handle"] == pytest.approx(3.0 * MM, abs=0.2 * MM)
    finally:
        link.close()
        session.close()


def test_peers_without_a_valid_client_certificate_cannot_connect_or_command(pki, tls_slave):
    boss_s, boss = master(tls_slave.endpoint, tls=tls(pki, "master"))  # the real master watches
    try:
        base = measured(boss)
        for label, opts in (("no client certificate", TlsOptions(pki["ca"]["cert"], mutual=False)),
                            ("certificate from another CA", TlsOptions(pki["ca"]["cert"], pki["evil"]["cert"],
                                                                       pki["evil"]["key"]))):
            from master.link import MasterLink
            from shared.contract.keys import Keys
            s = open_session(TransportOptions(connect=(tls_slave.endpoint,), tls=opts))
            intruder = MasterLink(s, Keys())
            time.sleep(1.0)
            assert not intruder.slave_alive and "measured" not in intruder.latest, label  # not connected
            intruder.send_command("enable")
            intruder.send_command("estop")
            for _ in range(50):
                intruder.send_servo("handle", 10.0 * MM, False)
            time.sleep(0.3)
            m = measured(boss)
            assert m["servo_received"] == base["servo_received"] and m["faults"] == [] and not m["enabled"], label
            intruder.close()
            s.close()
    finally:
        boss.close()
        boss_s.close()


def test_access_control_lets_only_the_master_identity_publish_on_master_keys(pki, tls_slave):
    """A peer with a valid certificate of another name connects and may read, but its
    commands and targets never reach the slave."""
    rogue_s, rogue = master(tls_slave.endpoint, tls=tls(pki, "rogue"))
    try:
        assert rogue.slave_alive and "measured" in rogue.latest  # it can read the slave's state
        base = measured(rogue)
        rogue.send_command("enable")
        rogue.send_command("estop")
        stream(rogue, 0.5, "handle", 10.0 * MM)
        m = measured(rogue)
        assert m["servo_received"] == base["servo_received"]
        assert m["faults"] == [] and m["enabled"] is False
        assert m["handle_setpoint"] == pytest.approx(base["handle_setpoint"], abs=1e-9)
    finally:
        rogue.close()
        rogue_s.close()
    session, link = master(tls_slave.endpoint, tls=tls(pki, "master"))
    try:
        link.send_command("enable")
        stream(link, 0.5, "handle", 2.0 * MM)
        assert wait_for(lambda: measured(link)["servo_received"] > base["servo_received"], 2.0)
        assert measured(link)["enabled"]
    finally:
        link.close()
        session.close()


def test_user_password_authentication_and_access_control_by_user_name(tmp_path):
    """Without TLS: Zenoh user/password authentication; only the user ``master`` commands."""
    from master.link import MasterLink
    from shared.contract.keys import Keys
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("master:m-secret\nrogue:r-secret\nslave:s-secret\n")
    (tmp_path / "pw").write_text("s-secret\n")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with SlaveProc(endpoint, "--user", "slave", "--password-file", str(tmp_path / "pw"), "--auth-dictionary",
                   str(dictionary), "--acl-master-user", "master"):
        def connect(user, password):
            s = open_session(TransportOptions(connect=(endpoint,), user=user, password=password,
                                              auth_dictionary=str(dictionary)))
            link = MasterLink(s, Keys())
            wait_for(lambda: "measured" in link.latest, 3.0)
            return s, link
        bad_s, bad = connect("master", "wrong")
        assert "measured" not in bad.latest  # a wrong password does not connect
        bad.close()
        bad_s.close()
        rogue_s, rogue = connect("rogue", "r-secret")
        base = measured(rogue)
        rogue.send_command("enable")
        stream(rogue, 0.4, "handle", 5.0 * MM)
        assert measured(rogue)["servo_received"] == base["servo_received"] and not measured(rogue)["enabled"]
        rogue.close()
        rogue_s.close()
        s, link = connect("master", "m-secret")
        link.send_command("enable")
        stream(link, 0.8, "handle", 2.0 * MM)
        assert measured(link)["enabled"] and measured(link)["handle"] == pytest.approx(2.0 * MM, abs=0.2 * MM)
        link.close()
        s.close()
