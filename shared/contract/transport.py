"""Zenoh transport configuration for master and slave, built from command-line options.

Both programs take Zenoh's usual flags (``--mode``, ``--connect``, ``--listen``, ``--config``)
plus TLS with mutual authentication, user/password authentication and the slave's
access-control rules. :func:`build_config` is pure (options → JSON5-ready dict, the
``--config`` file's contents are the base); :func:`open_session` is the only place that
touches Zenoh.

Multicast scouting is off unless asked for (``--scouting``): a bench or hospital network
should only see the endpoints it was told about.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.contract.keys import Keys

DROP_WAIT_US = 5000
"""How long (µs) a message published with CongestionControl.DROP may wait for queue space."""


@dataclass(frozen=True)
class TlsOptions:
    """PEM files. ``cert``/``key`` serve both for listening and connecting (mutual TLS)."""

    root_ca: str
    cert: str | None = None
    key: str | None = None
    mutual: bool = True


@dataclass(frozen=True)
class AclOptions:
    """Access control on the slave: only ``master_subject`` may publish on ``master/*`` and
    hold ``alive/master``; everyone may read. The subject is matched by TLS certificate
    common name and/or user name."""

    catheter_id: str
    master_cert_cn: str | None = None
    master_user: str | None = None


@dataclass(frozen=True)
class TransportOptions:
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    multicast_scouting: bool = False
    tls: TlsOptions | None = None
    user: str | None = None
    password: str | None = None
    auth_dictionary: str | None = None
    """File of ``user:password`` lines that incoming peers are checked against."""
    acl: AclOptions | None = None
    extra: dict = field(default_factory=dict)
    """Further Zenoh config keys (dotted path → value)."""

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client"):
            raise ValueError(f"mode: must be 'peer' or 'client', got {self.mode!r}")
        for ep in (*self.connect, *self.listen):
            if "/" not in ep:
                raise ValueError(f"endpoint: expected PROTO/ADDRESS (tcp/127.0.0.1:7447), got {ep!r}")
        if (self.user is None) != (self.password is None):
            raise ValueError("user/password: give both or neither")
        if self.mode == "client" and not self.connect and not self.config_file:
            raise ValueError("connect: client mode needs at least one --connect endpoint")


def _set(cfg: dict, path: str, value: Any) -> None:
    cfg[path] = value


def _acl_rules(acl: AclOptions) -> dict:
    k = Keys(acl.catheter_id)
    subjects = [{"id": "anyone"}]
    master: dict[str, Any] = {"id": "master"}
    if acl.master_cert_cn:
        master["cert_common_names"] = [acl.master_cert_cn]
    if acl.master_user:
        master["usernames"] = [acl.master_user]
    if len(master) == 1:
        raise ValueError("acl: name the master by certificate common name or user name")
    subjects.append(master)
    reads = ["declare_subscriber", "query", "reply", "declare_queryable",
             "declare_liveliness_subscriber", "liveliness_query"]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": "read_all", "messages": reads, "flows": ["ingress", "egress"], "permission": "allow",
             "key_exprs": [f"{k.prefix}/**", "@/**"]},
            {"id": "slave_out", "messages": ["put", "delete", "liveliness_token"], "flows": ["ingress", "egress"],
             "permission": "allow", "key_exprs": [k.slave_all, k.alive_slave]},
            {"id": "master_in", "messages": ["put", "delete", "liveliness_token"], "flows": ["ingress", "egress"],
             "permission": "allow", "key_exprs": [k.master_all, k.alive_master]},
        ],
        "subjects": subjects,
        "policies": [
            {"id": "everyone_reads", "rules": ["read_all", "slave_out"], "subjects": ["anyone"]},
            {"id": "master_commands", "rules": ["master_in"], "subjects": ["master"]},
        ],
    }


def build_config(opts: TransportOptions) -> dict[str, Any]:
    """The Zenoh settings these options make, as ``{"key/path": JSON value}`` to insert on top of
    the ``--config`` file (or Zenoh's defaults). Pure apart from reading the config file."""
    cfg: dict[str, Any] = {"mode": opts.mode}
    if opts.connect:
        _set(cfg, "connect/endpoints", list(opts.connect))
    if opts.listen:
        _set(cfg, "listen/endpoints", list(opts.listen))
    if opts.multicast_scouting:
        _set(cfg, "scouting/multicast/enabled", True)
    elif not (opts.config_file and _file_config(opts.config_file).get_json("scouting/multicast/enabled") == "true"):
        _set(cfg, "scouting/multicast/enabled", False)
        # nor gossip: peers talk over the endpoints they were given (and through a link proxy
        # between them, never around it)
        _set(cfg, "scouting/gossip/enabled", False)
    # a real-time message that cannot be queued within 5 ms is dropped (a newer one follows):
    # Zenoh's 1 ms default drops targets on a busy machine although the link is fine
    _set(cfg, "transport/link/tx/queue/congestion_control/drop/wait_before_drop", DROP_WAIT_US)
    if opts.tls is not None:
        t = opts.tls
        for name, path in (("root_ca", t.root_ca), ("cert", t.cert), ("key", t.key)):
            if path is not None and not Path(path).is_file():
                raise ValueError(f"tls {name}: no such file {path!r}")
        if t.mutual and (t.cert is None or t.key is None):
            raise ValueError("tls: mutual authentication needs --tls-cert and --tls-key")
        tls = "transport/link/tls/"
        _set(cfg, tls + "root_ca_certificate", t.root_ca)
        _set(cfg, tls + "enable_mtls", t.mutual)
        if t.cert and t.key:
            for side in ("listen", "connect"):
                _set(cfg, f"{tls}{side}_certificate", t.cert)
                _set(cfg, f"{tls}{side}_private_key", t.key)
        for ep in (*opts.connect, *opts.listen):
            if not ep.startswith("tls/"):
                raise ValueError(f"endpoint: with TLS every endpoint must be tls/..., got {ep!r}")
    if opts.user is not None:
        _set(cfg, "transport/auth/usrpwd/user", opts.user)
        _set(cfg, "transport/auth/usrpwd/password", opts.password)
    if opts.auth_dictionary is not None:
        if not Path(opts.auth_dictionary).is_file():
            raise ValueError(f"auth_dictionary: no such file {opts.auth_dictionary!r}")
        _set(cfg, "transport/auth/usrpwd/dictionary_file", opts.auth_dictionary)
    if opts.acl is not None:
        _set(cfg, "access_control", _acl_rules(opts.acl))
    for path, value in opts.extra.items():
        _set(cfg, path, value)
    return cfg


def _file_config(path: str):
    import zenoh
    if not Path(path).is_file():
        raise ValueError(f"config: no such file {path!r}")
    try:
        return zenoh.Config.from_file(path)
    except Exception as exc:  # zenoh.ZError is not a ValueError
        raise ValueError(f"config: {path!r} is not a valid Zenoh config ({exc})") from None


def zenoh_config(opts: TransportOptions):
    """A ``zenoh.Config``: the ``--config`` file (or defaults) with :func:`build_config` on top."""
    import zenoh
    overrides = build_config(opts)
    cfg = _file_config(opts.config_file) if opts.config_file else zenoh.Config()
    for path, value in overrides.items():
        try:
            cfg.insert_json5(path, json.dumps(value))
        except Exception as exc:
            raise ValueError(f"zenoh config {path}: {exc}") from None
    return cfg


def open_session(opts: TransportOptions):
    """Open a Zenoh session; ValueError naming the cause when it cannot."""
    import zenoh
    cfg = zenoh_config(opts)
    try:
        return zenoh.open(cfg)
    except Exception as exc:
        raise ValueError(f"zenoh open: {exc}") from None


# --- command line --------------------------------------------------------------------------

def add_transport_args(parser: argparse.ArgumentParser) -> None:
    """Zenoh's usual flags plus security options, shared by catheter-slave and catheter-master."""
    g = parser.add_argument_group("transport (Zenoh)")
    g.add_argument("--id", default="cath0", help="catheter id (keys under catheter/<id>/)")
    g.add_argument("--mode", choices=("peer", "client"), default=None, help="Zenoh mode (default peer)")
    g.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", "-l", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable)")
    g.add_argument("--config", dest="zenoh_config", metavar="FILE", help="Zenoh JSON5 configuration file")
    g.add_argument("--scouting", action="store_true", help="enable multicast scouting (off by default)")
    g.add_argument("--tls-ca", metavar="PEM", help="root CA certificate; enables TLS (endpoints tls/...)")
    g.add_argument("--tls-cert", metavar="PEM", help="this side's certificate (mutual TLS)")
    g.add_argument("--tls-key", metavar="PEM", help="this side's private key (mutual TLS)")
    g.add_argument("--no-mtls", action="store_true", help="TLS without client certificates (not recommended)")
    g.add_argument("--user", help="user name for Zenoh user/password authentication")
    g.add_argument("--password-file", metavar="FILE", help="file holding the password for --user")
    g.add_argument("--auth-dictionary", metavar="FILE", help="user:password lines that peers are checked against")


def options_from_args(args: argparse.Namespace, acl: AclOptions | None = None) -> TransportOptions:
    tls = None
    if args.tls_ca:
        tls = TlsOptions(root_ca=args.tls_ca, cert=args.tls_cert, key=args.tls_key, mutual=not args.no_mtls)
    elif args.tls_cert or args.tls_key:
        raise ValueError("tls: --tls-cert/--tls-key need --tls-ca")
    password = None
    if args.password_file:
        if not args.user:
            raise ValueError("password_file: needs --user")
        password = Path(args.password_file).read_text().strip()
    elif args.user:
        raise ValueError("user: needs --password-file")
    return TransportOptions(mode=args.mode or _file_mode(args.zenoh_config), connect=tuple(args.connect), listen=tuple(args.listen),
                            config_file=args.zenoh_config, multicast_scouting=args.scouting, tls=tls,
                            user=args.user, password=password, auth_dictionary=args.auth_dictionary, acl=acl)


def _file_mode(config_file: str | None) -> str:
    if config_file:
        mode = json.loads(_file_config(config_file).get_json("mode") or "null")
        if mode in ("peer", "client"):
            return mode
    return "peer"
