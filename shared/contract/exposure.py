"""Secure by default: a slave or router that would be reachable off this machine without
anyone being checked refuses to run, unless told ``--insecure``.

An endpoint off loopback must be guarded: to *listen* on, by mutual TLS (a ``tls/`` or
``quic/`` endpoint with client certificates required) or a user/password dictionary that
checks who connects; to *connect* to, by this side's client certificate over mutual TLS or by
user/password. :func:`exposure` reads the effective Zenoh configuration (the ``--config``
file with the flags on top), so a file cannot slip an open endpoint past the check. Told
nowhere to listen, Zenoh would listen on every interface; :func:`default_listen` makes that
loopback instead.
"""
from __future__ import annotations

import dataclasses
import ipaddress
import json
import sys

from shared.contract.transport import TransportOptions, file_config, zenoh_config

LOOPBACK_HOSTS = ("localhost",)
_LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe")


def _endpoint_host(endpoint: str) -> tuple[str, str]:
    """(protocol, host) of ``proto/host:port[?config][#metadata]``; IPv6 hosts without brackets."""
    proto, _, rest = endpoint.partition("/")
    addr = rest.split("?", 1)[0].split("#", 1)[0]
    if addr.startswith("["):
        host = addr[1:addr.find("]")] if "]" in addr else addr[1:]
    else:
        host = addr.rsplit(":", 1)[0] if ":" in addr else addr
    return proto, host


def is_loopback(endpoint: str) -> bool:
    """True when ``endpoint`` only reaches this machine (127.0.0.0/8, ::1, localhost, Unix sockets)."""
    proto, host = _endpoint_host(endpoint)
    if proto in _LOCAL_PROTOCOLS:
        return True
    if host.lower() in LOOPBACK_HOSTS:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name resolves to anything


def _json(cfg, path: str):
    try:
        return json.loads(cfg.get_json(path) or "null")
    except Exception:
        return None


def _endpoints(cfg, side: str, mode: str) -> list[str]:
    eps = _json(cfg, f"{side}/endpoints")
    if isinstance(eps, dict):  # Zenoh's per-mode defaults
        eps = eps.get(mode) or []
    return [e for e in (eps or []) if isinstance(e, str)]


def exposure(opts: TransportOptions) -> list[str]:
    """Why these options would open the catheter to the network, one reason per endpoint: a
    non-loopback endpoint to listen on without mutual TLS or a user/password dictionary that
    checks who connects, or to connect to without a client certificate or user/password.
    Read from the effective Zenoh configuration (``--config`` file included). Empty = safe."""
    cfg = zenoh_config(opts)
    mode = json.loads(cfg.get_json("mode") or '"peer"')
    mtls = _json(cfg, "transport/link/tls/enable_mtls") is True
    has_cert = bool(_json(cfg, "transport/link/tls/connect_certificate"))
    dictionary = bool(_json(cfg, "transport/auth/usrpwd/dictionary_file"))
    user = bool(_json(cfg, "transport/auth/usrpwd/user")) and bool(_json(cfg, "transport/auth/usrpwd/password"))
    reasons = []
    for side in ("listen", "connect"):
        for ep in _endpoints(cfg, side, mode):
            if is_loopback(ep):
                continue
            tls = ep.split("/", 1)[0] in ("tls", "quic")
            if side == "listen" and not ((tls and mtls) or dictionary):
                reasons.append(f"{side} {ep}: not loopback, and neither mutual TLS (--tls-ca/--tls-cert/--tls-key, "
                               f"tls/ endpoint) nor user/password (--auth-dictionary) checks who connects")
            elif side == "connect" and not ((tls and mtls and has_cert) or user):
                reasons.append(f"{side} {ep}: not loopback, and neither mutual TLS nor user/password "
                               f"(--user/--password-file) authenticates this side")
    return reasons


LOOPBACK_DEFAULT_LISTEN = "tcp/127.0.0.1:0"
"""Where a slave or router listens when told nowhere (Zenoh's own default is every interface)."""


def default_listen(opts: TransportOptions, endpoint: str = LOOPBACK_DEFAULT_LISTEN) -> TransportOptions:
    """``opts`` listening on ``endpoint`` when neither the flags nor the ``--config`` file name a
    listen endpoint (clients do not listen)."""
    if opts.listen or opts.mode == "client":
        return opts
    if opts.config_file and isinstance(_json(file_config(opts.config_file), "listen/endpoints"), list):
        return opts  # the file names them (Zenoh's defaults read back as a per-mode object)
    if opts.tls is not None:
        endpoint = "tls/localhost:" + endpoint.rsplit(":", 1)[1]
    return dataclasses.replace(opts, listen=(endpoint,))


def refuse_or_warn(opts: TransportOptions, insecure: bool, prog: str) -> list[str]:
    """Secure by default: ValueError (one line) when :func:`exposure` finds a reason and
    ``insecure`` is not set; with ``insecure`` the reasons are printed on stderr and returned."""
    reasons = exposure(opts)
    if reasons and not insecure:
        raise ValueError(f"{prog}: refusing to run insecurely: {reasons[0]} (--insecure to run anyway)")
    for r in reasons:
        print(f"warning: {prog} runs INSECURE (--insecure): {r}", file=sys.stderr, flush=True)
    return reasons
