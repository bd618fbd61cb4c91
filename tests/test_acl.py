"""Per-catheter access control with mutual TLS over real Zenoh: through a router and peer to peer.

One rules file for every process: cath0's operator ``op0`` and slave ``slave0``, cath1's
``op1`` and ``slave1``, the router ``router`` as relay. A peer with a valid certificate of
another name (``rogue``) may connect and read, but nothing it publishes as a master or as a
slave reaches anyone, and cath1's operator cannot command cath0.
"""
import json
import shutil
import time

import pytest

from shared.contract.access import AccessPolicy
from shared.contract.devcerts import make_pki
from shared.contract.keys import Keys
from shared.contract.transport import TlsOptions, TransportOptions, open_session
from tests._teleop import RouterProc, SlaveProc, free_port, master, measured, stream, wait_for

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
MM = 1e-3
ROGUE_FORCE = 1.2345


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    p = make_pki(d, names=("router", "router-b", "slave0", "slave1", "op0", "op1", "rogue"))
    rules = {"relays": {"cert_common_names": ["router", "router-b"]},
             "catheters": {"cath0": {"master": {"cert_common_names": ["op0"]},
                                     "slave": {"cert_common_names": ["slave0"]}},
                           "cath1": {"master": {"cert_common_names": ["op1"]},
                                     "slave": {"cert_common_names": ["slave1"]}}}}
    p["acl"] = str(d / "acl.json")
    (d / "acl.json").write_text(json.dumps(rules))
    return p


def tls(pki, name):
    return TlsOptions(pki["ca"]["cert"], pki[name]["cert"], pki[name]["key"])


def tls_args(pki, name):
    return ("--tls-ca", pki["ca"]["cert"], "--tls-cert", pki[name]["cert"], "--tls-key", pki[name]["key"],
            "--acl", pki["acl"])


def rogue_publishes(session, keys: Keys, n: int = 200) -> None:
    """Well-formed slave messages with a force no slave measured, with and without source
    info, and a claim on the catheter's session token."""
    import zenoh
    token = session.liveliness().declare_token(keys.alive_slave_session(str(session.zid())))
    pubs = [session.declare_publisher(keys.feedback), session.declare_publisher(keys.measured)]
    body = [{"force": ROGUE_FORCE, "band": "excessive", "contact": True},
            {"mode": "force", "handle": 0.02, "handle_setpoint": 0.02, "tip": [0.05, 0.01, 1.0],
             "force_estimate": ROGUE_FORCE, "force_measured": ROGUE_FORCE, "band": "excessive", "contact": True,
             "faults": [], "rejected": 0}]
    for k in range(n):
        for pub, b in zip(pubs, body):
            payload = json.dumps({"v": 1, "seq": 10**9 + k, "stamp": time.time(), **b}).encode()
            pub.put(payload, source_info=zenoh.SourceInfo(pub.id, k) if k % 2 else None)
        time.sleep(0.002)
    time.sleep(0.3)
    token.undeclare()


def nothing_from_the_rogue(link) -> None:
    """The master's counters: nothing of the rogue's arrived (so none was accepted either), and
    the feedback it shows is the slave's."""
    assert link.inbound.rejected == {}, link.inbound.rejected
    assert len(link.inbound.sessions_seen) == 1
    assert measured(link)["force_measured"] != ROGUE_FORCE
    assert (link.snapshot().get("feedback") or {}).get("force") != ROGUE_FORCE


def only_its_master_asks_the_slave(pki, endpoint, keys):
    """Anyone may ask ``slave/config``; a question that claims the slave (a lease) only its master:
    a queryable under the slave's identity answers cath0's operator, never cath1's nor a rogue."""
    extra = open_session(TransportOptions(mode="client", connect=(endpoint,), tls=tls(pki, "slave0")))
    asked = []
    q = extra.declare_queryable(f"{keys.prefix}/slave/lease", lambda query: (asked.append(1),
                                                                             query.reply(query.key_expr, b"{}")))
    try:
        time.sleep(0.5)
        for name, answered in (("op0", True), ("op1", False), ("rogue", False)):
            s = open_session(TransportOptions(mode="client", connect=(endpoint,), tls=tls(pki, name)))
            try:
                time.sleep(0.3)
                config = [r for r in s.get(keys.config, timeout=2.0) if r.ok is not None]
                lease = [r for r in s.get(f"{keys.prefix}/slave/lease", timeout=1.0) if r.ok is not None]
                assert config, name  # the public queryable answers everyone
                assert bool(lease) is answered, name
            finally:
                s.close()
        assert len(asked) == 1  # the others' questions never reached it
    finally:
        q.undeclare()
        extra.close()


def test_through_a_router_each_operator_commands_only_its_catheter(pki):
    """cath0's slave and operator run without rules of their own: the router's alone keep
    cath1's operator and the rogue out."""
    r = f"tls/localhost:{free_port()}"
    client = ("--mode", "client", "--connect", r)
    with RouterProc(r, *tls_args(pki, "router")) as router, \
            SlaveProc(None, "--id", "cath0", *client, *tls_args(pki, "slave0")[:-2]), \
            SlaveProc(None, "--id", "cath1", *client, *tls_args(pki, "slave1")):
        assert router.ready["insecure"] == []
        acl = AccessPolicy.load(pki["acl"])
        k0, k1 = Keys("cath0"), Keys("cath1")
        s0, op0 = master(r, tls=tls(pki, "op0"), keys=k0, mode="client")
        s1, op1 = master(r, tls=tls(pki, "op1"), keys=k1, mode="client", acl=acl)
        try:
            assert op0.slave_alive and op1.slave_alive
            base0 = measured(op0)
            # cath1's operator drives cath1
            op1.send_command("enable")
            stream(op1, 0.8, "handle", 3.0 * MM)
            assert wait_for(lambda: abs(measured(op1)["handle"] - 3.0 * MM) < 0.2 * MM, 2.0)
            # ... and cannot command cath0: its commands and targets never arrive there
            intrude = open_session(TransportOptions(mode="client", connect=(r,), tls=tls(pki, "op1")))
            from master.link import MasterLink
            wrong = MasterLink(intrude, k0)
            try:
                assert wait_for(lambda: "measured" in wrong.latest, 3.0)  # it can read cath0
                wrong.send_command("enable")
                stream(wrong, 0.6, "handle", 5.0 * MM)
                time.sleep(0.2)
                m0 = measured(op0)
                assert m0["servo_received"] == base0["servo_received"] and m0["rejected"] == base0["rejected"]
                assert not m0["enabled"] and m0["faults"] == []
                assert m0["handle_setpoint"] == pytest.approx(base0["handle_setpoint"], abs=1e-9)
            finally:
                wrong.close()
                intrude.close()
            # cath0's own operator still can
            op0.send_command("enable")
            stream(op0, 0.6, "handle", 2.0 * MM)
            assert measured(op0)["enabled"] and measured(op0)["servo_received"] > base0["servo_received"]
            # a valid certificate that is not cath0's slave cannot speak for it
            rs = open_session(TransportOptions(mode="client", connect=(r,), tls=tls(pki, "rogue")))
            try:
                rogue_publishes(rs, k0)
            finally:
                rs.close()
            nothing_from_the_rogue(op0)
            assert op0.inbound.accepted > 0
            only_its_master_asks_the_slave(pki, r, k0)
        finally:
            for link, s in ((op0, s0), (op1, s1)):
                link.close()
                s.close()


@pytest.mark.parametrize("acl_on_master", [True, False])
def test_peer_to_peer_a_valid_certificate_that_is_not_the_slave_cannot_feed_the_master(pki, acl_on_master):
    """The master listens too (peers may connect to it): with the rules, the rogue's slave/*
    messages are refused at the master's door; without them (the control) they arrive, and the
    master's sequence check drops and counts them."""
    sp, mp = free_port(), free_port()
    with SlaveProc(f"tls/localhost:{sp}", *tls_args(pki, "slave0")):
        opts = TransportOptions(connect=(f"tls/localhost:{sp}",), listen=(f"tls/localhost:{mp}",), tls=tls(pki, "op0"),
                                acl=AccessPolicy.load(pki["acl"]) if acl_on_master else None)
        from master.link import MasterLink
        session = open_session(opts)
        link = MasterLink(session, Keys("cath0"))
        try:
            assert wait_for(lambda: link.slave_alive and "measured" in link.latest, 10.0)
            rs = open_session(TransportOptions(connect=(f"tls/localhost:{mp}",), tls=tls(pki, "rogue")))
            try:
                rogue_publishes(rs, Keys("cath0"))
            finally:
                rs.close()
            if acl_on_master:
                nothing_from_the_rogue(link)
            else:
                rej = link.inbound.rejected
                assert rej["slave/feedback"] == {"foreign_publisher": 100, "unattributed": 100}
                assert rej["slave/measured"] == {"foreign_publisher": 100, "unattributed": 100}
                assert measured(link)["force_measured"] != ROGUE_FORCE
        finally:
            link.close()
            session.close()


def test_two_sites_linked_by_two_routers_keep_the_rules(pki):
    """Operator site router ``router`` and catheter site router ``router-b`` (it connects to the
    first; each trusts the other as relay): cath0's operator drives cath0 across both, cath1's
    operator cannot, and a rogue at the operator site cannot feed cath0's master."""
    ra, rb = f"tls/localhost:{free_port()}", f"tls/localhost:{free_port()}"
    with RouterProc(ra, *tls_args(pki, "router")), RouterProc(rb, "--connect", ra, *tls_args(pki, "router-b")), \
            SlaveProc(None, "--id", "cath0", "--mode", "client", "--connect", rb, *tls_args(pki, "slave0")):
        k0 = Keys("cath0")
        s0, op0 = master(ra, tls=tls(pki, "op0"), keys=k0, mode="client")
        s1, op1 = master(ra, tls=tls(pki, "op1"), keys=k0, mode="client")
        try:
            assert op0.slave_alive and op1.slave_alive  # both may read across the sites
            base = measured(op0)
            op1.send_command("enable")
            stream(op1, 0.5, "handle", 4.0 * MM)
            time.sleep(0.2)
            assert measured(op0)["servo_received"] == base["servo_received"] and not measured(op0)["enabled"]
            op0.send_command("enable")
            stream(op0, 0.8, "handle", 2.0 * MM)
            assert wait_for(lambda: abs(measured(op0)["handle"] - 2.0 * MM) < 0.2 * MM, 2.0)
            rs = open_session(TransportOptions(mode="client", connect=(ra,), tls=tls(pki, "rogue")))
            try:
                rogue_publishes(rs, k0)
            finally:
                rs.close()
            nothing_from_the_rogue(op0)
        finally:
            for link, s in ((op0, s0), (op1, s1)):
                link.close()
                s.close()
