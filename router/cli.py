"""``catheter-router``: a Zenoh router that masters and slaves join as clients, and that links
sites to other routers.

Zenoh's own router (``zenohd``) is not installed from PyPI, so this is a router-mode Zenoh
session opened from Python with the same options the slave and master take: listen/connect
endpoints, mutual TLS, user/password (``--auth-dictionary`` checks who connects), the
access-control rules (``--acl FILE``, ``--acl-*``), ``--config`` for anything else. Routers
route among themselves (link state): two routers that connect to each other carry the
catheters of both sites.

Secure by default: a non-loopback endpoint without mutual TLS or user/password is refused
(exit 2) unless ``--insecure``. The first line on stdout is a JSON object
(``{"ready": true, "zid": ..., "listen": [...], "connect": [...], "insecure": [...]}``); it then
routes until SIGINT/SIGTERM or ``--duration``.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from shared.cli import UsageError, run_cli
from shared.contract.exposure import default_listen, refuse_or_warn
from shared.contract.transport import add_transport_args, open_session, options_from_args


def configure(p: argparse.ArgumentParser) -> None:
    add_transport_args(p, modes=False)
    p.add_argument("--insecure", action="store_true",
                   help="run even on a non-loopback endpoint without mutual TLS or user/password (warns on stderr)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")


def run(args) -> int:
    topts = options_from_args(args, mode="router")
    if not topts.listen and not topts.connect and not topts.config_file:
        raise UsageError("catheter-router: give at least one --listen ENDPOINT (e.g. tcp/127.0.0.1:7447)")
    topts = default_listen(topts)  # Zenoh's default would be every interface
    insecure = refuse_or_warn(topts, args.insecure, "catheter-router")
    session = open_session(topts)
    done = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: done.set())
        signal.signal(signal.SIGINT, lambda *_: done.set())
    print(json.dumps({"ready": True, "zid": str(session.zid()), "listen": list(topts.listen),
                      "connect": list(topts.connect), "insecure": insecure}), flush=True)
    try:
        done.wait(args.duration)
    finally:
        session.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] != ["run"]:  # one command: its options are the program's (``--help`` included)
        argv.insert(0, "run")
    return run_cli("catheter-router", "Zenoh router for catheter masters and slaves (sites, access control).",
                   {"run": ("router.cli", "run the router")}, argv)


if __name__ == "__main__":
    sys.exit(main())
