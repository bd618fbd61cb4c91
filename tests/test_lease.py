"""The slave's lease (pure) and its place in validation on receipt: only the holder's messages
pass, a refused message changes no sequence state, an e-stop passes from anyone."""
import json

import pytest

from shared.contract.messages import Rejected, decode, encode
from shared.contract.validation import InboundValidator
from slave.lease import Lease

A, B = "a" * 16, "b" * 16
NOW = 1_800_000_000.0


def test_grant_renew_refuse_expire_release_and_drop():
    lease = Lease(ttl=1.0)
    assert lease.check(None, 0.0).startswith("lease: none held")
    r = lease.acquire(A, "alice", 0.0)
    assert r.granted and r.changed and r.ttl == 1.0
    assert lease.acquire(A, "alice", 0.5).granted and not lease.acquire(A, "alice", 0.6).changed  # renewals
    r = lease.acquire(B, "bob", 0.7)
    assert not r.granted and r.holder_name == "alice" and "commanded by alice" in r.reason
    assert r.expires_in == pytest.approx(0.9)
    assert lease.check(A, 1.5) is None and "commanded by alice" in lease.check(B, 1.5)
    assert "expired" in lease.check(A, 1.7)  # not renewed for ttl
    r = lease.acquire(B, "bob", 1.7)
    assert r.granted and r.changed and lease.holder_name(1.7) == "bob"
    assert not lease.release(A) and lease.release(B) and lease.holder_name(1.8) is None
    lease.acquire(A, "alice", 2.0)
    assert lease.drop() == "alice" and lease.check(A, 2.1) == "lease: not granted to this master"
    assert not lease.acquire("short", "x", 3.0).granted  # holder ids: 8-64 of [A-Za-z0-9_-]
    with pytest.raises(ValueError, match="ttl"):
        Lease(ttl=0.0)


def servo(seq: int, lease: str | None, stamp: float = NOW - 0.01) -> bytes:
    msg = {"v": 1, "seq": seq, "stamp": stamp, "mode": "handle", "value": 0.003, "motion_compensation": False}
    if lease is not None:
        msg["lease"] = lease
    return json.dumps(msg).encode()


def test_validator_authorizes_after_age_and_order_and_remembers_nothing_it_refused():
    lease = Lease()
    lease.acquire(A, "alice", 0.0)
    v = InboundValidator(clock=lambda: NOW, authorize=lambda key, msg: (
        None if key == "command" and msg["command"] == "estop" else
        (lambda r: r.split(": ", 1)[1] if r else None)(lease.check(msg.get("lease"), 0.1))))
    with pytest.raises(Rejected) as exc:
        v.servo(servo(100, B))
    assert exc.value.reason == "lease" and "alice" in str(exc.value)
    assert v.servo(servo(5, A)).lease == A  # the refused seq 100 was not remembered
    with pytest.raises(Rejected) as exc:
        v.servo(servo(5, A))
    assert exc.value.reason == "out_of_order"  # a replay of the holder's own target
    with pytest.raises(Rejected) as exc:
        v.servo(servo(6, A, stamp=NOW - 0.5))
    assert exc.value.reason == "stale"
    stop = json.dumps({"v": 1, "seq": 1, "stamp": NOW, "command": "estop"}).encode()
    assert v.command(stop).command.value == "estop"  # anyone may stop the catheter
    with pytest.raises(Rejected) as exc:
        v.command(json.dumps({"v": 1, "seq": 2, "stamp": NOW, "command": "enable", "lease": B}).encode())
    assert exc.value.reason == "lease"


def test_clock_offset_moves_the_senders_stamp_onto_the_receivers_clock():
    v = InboundValidator(clock=lambda: NOW, clock_offset=-2.0)  # the sender's clock is 2 s behind
    assert v.servo(servo(1, None, stamp=NOW - 2.0 - 0.01)).seq == 1
    with pytest.raises(Rejected) as exc:
        v.servo(servo(2, None, stamp=NOW - 0.01))  # without the offset this stamp is 2 s ahead
    assert exc.value.reason == "future"


def test_lease_messages_and_their_bounds():
    req = {"v": 1, "seq": 1, "stamp": NOW, "op": "acquire", "holder": A, "name": "alice", "t0": NOW,
           "offset": None, "rtt": None}
    assert decode("lease_request", encode("lease_request", req))["holder"] == A
    for bad in ({"op": "steal"}, {"holder": "x"}, {"holder": "y" * 65}, {"extra": 1}, {"t0": "now"}):
        with pytest.raises(Rejected):
            decode("lease_request", json.dumps(req | bad).encode())
    with pytest.raises(Rejected):
        decode("servo", servo(1, "z" * 65))
