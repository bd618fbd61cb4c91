"""Transport builder: Zenoh configs from options and command-line flags, accepted by Zenoh."""
import argparse
import json

import pytest

from shared.contract.transport import (AclOptions, TlsOptions, TransportOptions, add_transport_args,
                                       build_config, options_from_args, zenoh_config)


def parse(argv):
    p = argparse.ArgumentParser()
    add_transport_args(p)
    return options_from_args(p.parse_args(argv))


def test_peer_defaults_turn_multicast_scouting_off():
    cfg = build_config(TransportOptions(listen=("tcp/127.0.0.1:7447",)))
    assert cfg["mode"] == "peer"
    assert cfg["scouting/multicast/enabled"] is False
    assert cfg["listen/endpoints"] == ["tcp/127.0.0.1:7447"]
    zenoh_config(TransportOptions(listen=("tcp/127.0.0.1:7447",)))  # Zenoh accepts it


def test_flags_map_to_zenoh_keys():
    opts = parse(["--mode", "client", "--connect", "tcp/127.0.0.1:1", "-e", "tcp/127.0.0.1:2", "--scouting"])
    cfg = build_config(opts)
    assert cfg["mode"] == "client"
    assert cfg["connect/endpoints"] == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert cfg["scouting/multicast/enabled"] is True


def test_config_file_is_the_base_and_flags_override(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('// a Zenoh JSON5 file\n{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] },'
                 ' scouting: { multicast: { enabled: true } }, queries_default_timeout: 1234 }')
    zc = zenoh_config(parse(["--config", str(f), "--listen", "tcp/127.0.0.1:5"]))
    assert zc.get_json("queries_default_timeout") == "1234"
    assert json.loads(zc.get_json("mode")) == "client"  # no --mode: the file's mode stands
    assert zc.get_json("scouting/multicast/enabled") == "true"  # the file asked for it
    assert json.loads(zc.get_json("listen/endpoints")) == ["tcp/127.0.0.1:5"]
    zc = zenoh_config(parse(["--config", str(f), "--mode", "peer"]))
    assert json.loads(zc.get_json("mode")) == "peer"


def test_tls_sets_mutual_authentication_keys(tmp_path):
    for n in ("ca.pem", "me.pem", "me.key"):
        (tmp_path / n).write_text("x")
    opts = TransportOptions(listen=("tls/localhost:7447",),
                            tls=TlsOptions(str(tmp_path / "ca.pem"), str(tmp_path / "me.pem"), str(tmp_path / "me.key")))
    cfg = build_config(opts)
    tls = {k.rsplit("/", 1)[1]: v for k, v in cfg.items() if k.startswith("transport/link/tls/")}
    assert tls["enable_mtls"] is True
    assert tls["root_ca_certificate"].endswith("ca.pem")
    assert tls["listen_certificate"] == tls["connect_certificate"]
    assert tls["listen_private_key"].endswith("me.key")
    zc = zenoh_config(opts)
    assert zc.get_json("transport/link/tls/enable_mtls") == "true"


def test_user_password_and_acl():
    cfg = build_config(TransportOptions(user="master", password="pw",
                                        acl=AclOptions("cath0", master_cert_cn="master", master_user="master")))
    assert cfg["transport/auth/usrpwd/user"] == "master" and cfg["transport/auth/usrpwd/password"] == "pw"
    acl = cfg["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    subjects = {s["id"]: s for s in acl["subjects"]}
    # a certificate name or a user name each match on their own (one subject per kind)
    assert subjects["cath0_master_cn"] == {"id": "cath0_master_cn", "cert_common_names": ["master"]}
    assert subjects["cath0_master_user"] == {"id": "cath0_master_user", "usernames": ["master"]}
    rule = next(r for r in acl["rules"] if r["id"] == "cath0_master_owns")
    assert "catheter/cath0/master/**" in rule["key_exprs"] and rule["flows"] == ["ingress"]
    pol = next(p for p in acl["policies"] if "cath0_master_owns" in p["rules"])
    assert sorted(pol["subjects"]) == ["cath0_master_cn", "cath0_master_user"]
    # the slave side names nobody here: no policy lets anyone send slave/* into this node
    assert not any(r["id"] == "cath0_slave_owns" for r in acl["rules"])
    zenoh_config(TransportOptions(acl=AclOptions("cath0", master_user="master")))


@pytest.mark.parametrize("kw, match", [
    ({"mode": "server"}, "mode"),
    ({"connect": ("127.0.0.1:7447",)}, "endpoint"),
    ({"mode": "client"}, "connect"),
    ({"user": "u"}, "user/password"),
])
def test_bad_options_name_the_parameter(kw, match):
    with pytest.raises(ValueError, match=match):
        TransportOptions(**kw)


def test_tls_needs_tls_endpoints_and_files(tmp_path):
    (tmp_path / "ca.pem").write_text("x")
    with pytest.raises(ValueError, match="no such file"):
        build_config(TransportOptions(tls=TlsOptions(str(tmp_path / "nope.pem"), mutual=False)))
    with pytest.raises(ValueError, match="tls/"):
        build_config(TransportOptions(listen=("tcp/127.0.0.1:1",), tls=TlsOptions(str(tmp_path / "ca.pem"), mutual=False)))
    with pytest.raises(ValueError, match="mutual"):
        build_config(TransportOptions(tls=TlsOptions(str(tmp_path / "ca.pem"))))
