"""``catheter-master console``: the operator console (keyboard, scripted session or serial knob).

Attaching: the live slaves are found by their liveliness tokens (``--list`` prints them); the
console attaches to ``--id``, to the only one, or (keyboard, several) to the one picked with a
key. It then takes the slave's lease (a second console on the same catheter is refused, exit 2,
naming who commands) and reads the slave's limits, to which it clamps every target.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from shared.contract.keys import Keys
from shared.contract.transport import add_transport_args, open_session, options_from_args


def configure(p: argparse.ArgumentParser) -> None:
    add_transport_args(p)
    p.set_defaults(id=None)  # no --id: the only live catheter, or the one picked in the console
    p.add_argument("--list", action="store_true", help="print the live catheters (liveliness) and exit")
    p.add_argument("--clock-offset-s", type=float, default=0.0, metavar="X",
                   help="test option: run on a wall clock X s ahead (negative: behind)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--script", metavar="FILE.toml", help="scripted session of timed targets")
    src.add_argument("--knob", metavar="PORT", help="1-DOF serial knob/haptic device (path or pyserial URL)")
    p.add_argument("--knob-baud", type=int, default=115200)
    p.add_argument("--ff-gain", type=float, default=1.0, help="force feedback gain, device units per N")
    p.add_argument("--ff-limit", type=float, default=1.0, help="force feedback saturation, device units")
    p.add_argument("--time-scale", type=float, default=1.0, help="stretch (>1) or compress a script's timeline")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--rate", type=float, default=500.0, help="servo stream rate, Hz")
    p.add_argument("--log", metavar="FILE.mcap", help="record every channel to an MCAP session log")
    p.add_argument("--report", metavar="DIR", help="after the session, write plots + summary.json here (needs --log)")
    p.add_argument("--view", action="store_true", help="meshcat viewer; prints its address")
    p.add_argument("--no-console", action="store_true", help="do not draw the terminal console")
    p.add_argument("--wait", type=float, default=15.0, help="wait this long (s) for the slave's liveliness token")
    p.add_argument("--json", action="store_true", help="print a JSON summary at the end")


def _find_catheter(session, args, keyboard: bool) -> str:
    """The catheter id to attach to (see the module docstring); ValueError when there is none to pick."""
    from master.link import live_slaves
    if args.id is not None:
        return args.id
    t0 = time.monotonic()
    ids = live_slaves(session)
    while not ids and time.monotonic() - t0 < args.wait:
        time.sleep(0.2)
        ids = live_slaves(session)
    if not ids:
        raise ValueError(f"slave: no live catheter (catheter/*/alive/slave) within {args.wait} s")
    if len(ids) == 1:
        return ids[0]
    if keyboard and os.isatty(sys.stdin.fileno()):
        from master.console import choose_catheter
        return choose_catheter(ids, sys.stdin.fileno(), sys.stderr)
    raise ValueError(f"slave: {len(ids)} catheters live ({', '.join(ids)}); attach to one with --id")


def _list(args) -> int:
    from master.link import live_slaves
    session = open_session(options_from_args(args))
    try:
        t0 = time.monotonic()
        ids = live_slaves(session)
        while not ids and time.monotonic() - t0 < min(args.wait, 3.0):
            time.sleep(0.2)
            ids = live_slaves(session)
    finally:
        session.close()
    if args.json:
        print(json.dumps({"catheters": ids}), flush=True)
    else:
        print("\n".join(ids) if ids else "no live catheter", flush=True)
    return 0


def run(args) -> int:
    from master.app import MasterApp
    from master.feedback import FeedbackRenderer
    from master.inputs import KeyboardInput, ScriptedSession, SerialKnob
    from master.limits import SlaveLimits
    from master.link import MasterLink
    from master.session_log import SessionLog

    if args.list:
        return _list(args)
    if not np.isfinite(args.clock_offset_s):
        raise ValueError("clock_offset_s: must be a finite number of seconds")
    skew = float(args.clock_offset_s)
    if args.report and not args.log:
        raise ValueError("report: needs --log FILE.mcap")
    renderer = FeedbackRenderer(gain=args.ff_gain, limit=args.ff_limit)
    topts = options_from_args(args)
    state_ref = {}
    if args.script:
        device = ScriptedSession(args.script, time_scale=args.time_scale)
    elif args.knob:
        device = SerialKnob(args.knob, baud=args.knob_baud, mode_of=lambda: state_ref["app"].state.mode,
                            value_of=lambda mode: getattr(state_ref["app"].state, mode))
    else:
        if not os.isatty(sys.stdin.fileno()) and args.no_console:
            raise ValueError("keyboard: stdin is not a terminal; use --script or --knob")
        device = KeyboardInput(sys.stdin.fileno())
    log = None
    session = open_session(topts)
    try:
        keys = Keys(_find_catheter(session, args, keyboard=not (args.script or args.knob)))
        if args.log:
            meta = {"id": args.id, "source": "script" if args.script else ("knob" if args.knob else "keyboard")}
            if args.script:
                meta["script"] = os.path.basename(args.script)
                meta["phases"] = json.dumps(device.phases())
                meta["setpoint_gf"] = str(device.meta.get("setpoint_gf", 20.0))
            log = SessionLog(args.log, keys, metadata=meta)
        link = MasterLink(session, keys, on_message=log.record if log else None,
                          clock=(lambda: time.time() + skew) if skew else time.time)
        t_wait = time.monotonic()
        while not link.slave_alive and time.monotonic() - t_wait < args.wait:
            time.sleep(0.01)
        if not link.slave_alive:
            raise ValueError(f"slave: no liveliness token on {keys.alive_slave} within {args.wait} s")
        try:
            link.acquire()  # a second console on this catheter stops here, naming who commands
        except ValueError:
            link.close()
            raise
        limits = SlaveLimits.from_config(link.query("config"))
        say = (lambda text: None) if not args.no_console else (
            lambda text: print(f"console: {text}", file=sys.stderr, flush=True))
        link.on_refusal = lambda cause, reason: say(f"the slave refused: {reason[:160]} "
                                                    "(further refusals for this cause are counted)")
        viewer = None
        if args.view:
            from master.viewer import CatheterViewer
            viewer = CatheterViewer()
            print(f"meshcat viewer: {viewer.url()}", file=sys.stderr, flush=True)
        console = None
        if not args.no_console:
            from master.console import TerminalConsole
            console = TerminalConsole()
        app = MasterApp(link, device, renderer, console=console, viewer=viewer, rate_hz=args.rate,
                        limits=limits, on_notice=say)
        state_ref["app"] = app
        t_start = time.time()
        if log is not None:
            log.metadata["t_start"] = repr(t_start)
        try:
            stats = app.run(duration=args.duration)
        finally:
            if console is not None:
                console.close()
            if viewer is not None:
                viewer.close()
        time.sleep(0.2)  # let the last measured messages arrive
        link.wait_recovered(1.0)  # and the gaps' messages be fetched from the slave's history
        link.flush_inbound_events(float("inf"))
        rtt = np.array(link.rtt) * 1e6
        summary = {
            "servo_sent": link.servo_sent, "measured_received": link.stats.measured_received,
            "measured_gaps": link.stats.measured_gaps, "measured_recovered": link.stats.measured_recovered,
            "events": link.stats.events,
            "rtt_p50_us": float(np.percentile(rtt, 50)) if rtt.size else None,
            "rtt_p99_us": float(np.percentile(rtt, 99)) if rtt.size else None,
            "commands": [c for _, c in stats.commands], "overruns": stats.overruns,
            "commands_resent": link.stats.commands_resent,
            "commands_unacknowledged": link.stats.commands_unacknowledged,
            "slave_lost": link.slave_lost_count,
            "inbound_rejected": link.inbound.rejected,
            "slave_insecure": link.slave_insecure,
            "inbound_accepted": link.inbound.accepted,
            "slave_sessions": list(link.inbound.sessions_seen),
            "feedback_suspect_steps": stats.feedback_suspect_steps,
            "warnings": [w for _, w in stats.warnings],
            "steps": stats.steps,
            "id": keys.catheter_id, "clamped": stats.clamped, "max_sent": dict(stats.max_sent),
            "slave_refused": dict(link.refusals), "clock_offset_s": link.clock_offset(),
            "lease_lost": link.lease_lost,
        }
        last = link.snapshot().get("measured") or {}
        summary["final"] = {"mode": last.get("mode"), "faults": last.get("faults"), "rejected": last.get("rejected"),
                            "handle_mm": (last.get("handle") or 0.0) * 1e3}
        link.close()
    finally:
        if log is not None:
            log.close()
        session.close()
        device.close()
    if args.log:
        summary["log"] = args.log
    if args.report:
        from master.report import write_report
        rep = write_report(args.log, args.report)
        summary["metrics"] = rep["metrics"]
        summary["report"] = args.report
    if args.json:
        print(json.dumps(summary, allow_nan=False), flush=True)
    else:
        print(f"session: {summary['servo_sent']} targets sent, {summary['measured_received']} states received, "
              f"rtt p50 {summary['rtt_p50_us']} us", file=sys.stderr)
    return 0
