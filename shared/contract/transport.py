"""Zenoh transport configuration for master and slave, built from command-line options.

Both programs take Zenoh's usual flags (``--mode``, ``--connect``, ``--listen``, ``--config``)
plus TLS with mutual authentication, user/password authentication and the slave's
access-control rules. :func:`build_config` is pure (options → JSON5-ready dict, the
``--config`` file's contents are the base); :func:`open_session` is the only place that
touches Zenoh.

Multicast scouting is off unless asked for (``--scouting``): a bench or hospital network
should only see the endpoints it was told about. Who may publish what is
:mod:`shared.contract.access`; refusing to run exposed is :mod:`shared.contract.exposure`.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.contract.access import AccessPolicy, CatheterAccess, Identity, zenoh_rules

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
    """Access control for one catheter from command-line names (see :mod:`shared.contract.access`):
    only ``master_*`` may publish on ``master/*`` and hold ``alive/master``, only ``slave_*`` on
    ``slave/*`` and ``alive/slave``, ``relay_*`` (routers) may forward both; everyone may read.
    An identity is a TLS certificate common name and/or a user name."""

    catheter_id: str
    master_cert_cn: str | None = None
    master_user: str | None = None
    slave_cert_cn: str | None = None
    slave_user: str | None = None
    relay_cert_cn: str | None = None
    relay_user: str | None = None

    def policy(self) -> AccessPolicy:
        def ident(cn, user):
            return Identity(tuple([cn] if cn else []), tuple([user] if user else []))
        master, slave = ident(self.master_cert_cn, self.master_user), ident(self.slave_cert_cn, self.slave_user)
        if not (master.named or slave.named):
            raise ValueError("acl: name the master or the slave by certificate common name or user name")
        return AccessPolicy({self.catheter_id: CatheterAccess(master, slave)},
                            ident(self.relay_cert_cn, self.relay_user))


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
    acl: AclOptions | AccessPolicy | None = None
    extra: dict = field(default_factory=dict)
    """Further Zenoh config keys (dotted path → value)."""

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"mode: must be 'peer', 'client' or 'router', got {self.mode!r}")
        for ep in (*self.connect, *self.listen):
            if "/" not in ep:
                raise ValueError(f"endpoint: expected PROTO/ADDRESS (tcp/127.0.0.1:7447), got {ep!r}")
        if (self.user is None) != (self.password is None):
            raise ValueError("user/password: give both or neither")
        if self.mode == "client" and not self.connect and not self.config_file:
            raise ValueError("connect: client mode needs at least one --connect endpoint")


def _set(cfg: dict, path: str, value: Any) -> None:
    cfg[path] = value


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
    elif not (opts.config_file and file_config(opts.config_file).get_json("scouting/multicast/enabled") == "true"):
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
        policy = opts.acl if isinstance(opts.acl, AccessPolicy) else opts.acl.policy()
        _set(cfg, "access_control", zenoh_rules(policy))
    for path, value in opts.extra.items():
        _set(cfg, path, value)
    return cfg


def file_config(path: str):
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
    cfg = file_config(opts.config_file) if opts.config_file else zenoh.Config()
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

def add_transport_args(parser: argparse.ArgumentParser, modes: bool = True) -> None:
    """Zenoh's usual flags plus security options, shared by catheter-slave, catheter-master and
    catheter-router (``modes=False``: no ``--mode``, the router is always a router)."""
    g = parser.add_argument_group("transport (Zenoh)")
    g.add_argument("--id", default="cath0", help="catheter id (keys under catheter/<id>/); the --acl-* names apply to it")
    if modes:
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
    a = parser.add_argument_group("access control (only a catheter's own identities publish on its keys)")
    a.add_argument("--acl", metavar="FILE", help="access-control rules file (JSON: catheters' master/slave "
                                                 "identities, relays)")
    for side, what in (("master", "master/* and alive/master"), ("slave", "slave/* and alive/slave"),
                       ("relay", "forwarded messages (a router)")):
        a.add_argument(f"--acl-{side}-cn", metavar="CN",
                       help=f"TLS certificate common name allowed to publish {what} for --id")
        a.add_argument(f"--acl-{side}-user", metavar="USER",
                       help=f"authenticated user allowed to publish {what} for --id")


def acl_from_args(args: argparse.Namespace) -> AccessPolicy | None:
    """The ``--acl`` file's policy with the ``--acl-*`` names added for ``--id``; None when no
    access control was asked for."""
    def ident(side: str) -> Identity:
        cn, user = getattr(args, f"acl_{side}_cn", None), getattr(args, f"acl_{side}_user", None)
        return Identity(tuple([cn] if cn else ()), tuple([user] if user else ()))
    master, slave, relays = ident("master"), ident("slave"), ident("relay")
    named = master.named or slave.named or relays.named
    policy = AccessPolicy.load(args.acl) if getattr(args, "acl", None) else None
    if policy is None:
        return AccessPolicy({args.id: CatheterAccess(master, slave)}, relays) if named else None
    return policy.with_catheter(args.id, master, slave, relays) if named else policy


def options_from_args(args: argparse.Namespace, acl: AclOptions | AccessPolicy | None = None,
                      mode: str | None = None) -> TransportOptions:
    """``mode``: forces the Zenoh mode (the router's); ``acl``: else read from the ``--acl*`` flags."""
    if acl is None:
        acl = acl_from_args(args)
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
    return TransportOptions(mode=mode or getattr(args, "mode", None) or _file_mode(args.zenoh_config), connect=tuple(args.connect), listen=tuple(args.listen),
                            config_file=args.zenoh_config, multicast_scouting=args.scouting, tls=tls,
                            user=args.user, password=password, auth_dictionary=args.auth_dictionary, acl=acl)


def _file_mode(config_file: str | None) -> str:
    if config_file:
        mode = json.loads(file_config(config_file).get_json("mode") or "null")
        if mode in ("peer", "client", "router"):
            return mode
    return "peer"
