"""The access-control policy: the rules file, its validation, and the Zenoh rules it makes."""
import json
import subprocess
import sys

import pytest

from shared.contract.access import AccessPolicy, Identity, zenoh_rules
from shared.contract.exposure import exposure
from shared.contract.transport import TransportOptions, zenoh_config

RULES = {"relays": {"cert_common_names": ["router"]},
         "catheters": {"cath0": {"master": {"cert_common_names": ["op0"], "usernames": ["op0u"]},
                                 "slave": {"cert_common_names": ["slave0"]}},
                       "cath1": {"master": {"usernames": ["op1"]}}}}


def test_rules_file_makes_one_policy_per_catheter_side_with_the_relays():
    acl = zenoh_rules(AccessPolicy.from_dict(RULES))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    pol = {p["id"]: p for p in acl["policies"]}
    assert sorted(pol["cath0_master_speaks"]["subjects"]) == ["cath0_master_cn", "cath0_master_user", "relay_cn"]
    assert sorted(pol["cath0_slave_speaks"]["subjects"]) == ["cath0_slave_cn", "relay_cn"]
    assert sorted(pol["cath1_slave_speaks"]["subjects"]) == ["relay_cn"]  # nobody named: relays only
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["cath0_slave_owns"]["key_exprs"] == ["catheter/cath0/slave/**", "catheter/cath0/alive/slave",
                                                      "catheter/cath0/alive/slave/**"]
    assert rules["cath0_slave_owns"]["flows"] == ["ingress"]
    assert set(rules["cath0_slave_owns"]["messages"]) >= {"put", "liveliness_token", "declare_queryable", "reply"}
    assert "put" not in rules["reads"]["messages"]  # reading is open, speaking is not
    # anyone may ask the public queryables; any other question to the slave is its master's
    assert rules["public_queries"]["key_exprs"] == ["catheter/*/slave/config", "catheter/*/slave/calibration", "@/**"]
    assert rules["cath0_master_asks"]["key_exprs"] == ["catheter/cath0/slave/**"]
    assert "cath0_master_asks" in pol["cath0_master_speaks"]["rules"]
    zenoh_config(TransportOptions(acl=AccessPolicy.from_dict(RULES)))  # Zenoh takes it


@pytest.mark.parametrize("bad, match", [
    ({"catheters": {}}, "at least one catheter"),
    ({"catheters": {"cath 0": {}}}, "catheter_id"),
    ({"catheters": {"cath0": {"operator": {}}}}, "catheters.cath0"),
    ({"catheters": {"cath0": {"master": {"cert_common_names": "op0"}}}}, "cert_common_names"),
    ({"catheters": {"cath0": {"master": {"names": ["op0"]}}}}, "catheters.cath0.master"),
    ({"relays": {"usernames": [""]}, "catheters": {"cath0": {}}}, "usernames"),
    ({"catheter": {}}, "expected"),
])
def test_bad_rules_name_what_is_wrong(bad, match):
    with pytest.raises(ValueError, match=match):
        AccessPolicy.from_dict(bad)


def test_merging_flags_into_a_file_policy():
    p = AccessPolicy.from_dict(RULES).with_catheter("cath1", slave=Identity(("slave1",)), relays=Identity(("r2",)))
    assert p.catheters["cath1"].slave.cert_common_names == ("slave1",)
    assert p.catheters["cath1"].master.usernames == ("op1",)
    assert p.relays.cert_common_names == ("router", "r2")


def test_a_bad_rules_file_is_one_line_and_status_2(tmp_path):
    f = tmp_path / "acl.json"
    f.write_text('{"catheters": {"cath0": {"master": {"cert_common_names": "op0"}}}}')
    for argv in (["-m", "router.cli", "--listen", "tcp/127.0.0.1:0", "--acl", str(f)],
                 ["-m", "router.cli", "--listen", "tcp/127.0.0.1:0", "--acl", str(tmp_path / "none.json")]):
        out = subprocess.run([sys.executable, *argv, "--duration", "0.2"], capture_output=True, text=True, timeout=30)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and "acl" in out.stderr


def test_exposure_reads_the_config_file_too(tmp_path):
    cfg = tmp_path / "z.json5"
    cfg.write_text(json.dumps({"mode": "peer", "listen": {"endpoints": ["tcp/0.0.0.0:7447"]}}))
    reasons = exposure(TransportOptions(config_file=str(cfg)))
    assert len(reasons) == 1 and "tcp/0.0.0.0:7447" in reasons[0]
    cfg.write_text(json.dumps({"mode": "peer", "listen": {"endpoints": ["tcp/127.0.0.1:7447"]}}))
    assert exposure(TransportOptions(config_file=str(cfg))) == []
