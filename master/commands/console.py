"""``catheter-master console``: the operator console (keyboard, scripted session or serial knob)."""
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


def run(args) -> int:
    from master.app import MasterApp
    from master.feedback import FeedbackRenderer
    from master.inputs import KeyboardInput, ScriptedSession, SerialKnob
    from master.link import MasterLink
    from master.session_log import SessionLog

    keys = Keys(args.id)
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
        if args.log:
            meta = {"id": args.id, "source": "script" if args.script else ("knob" if args.knob else "keyboard")}
            if args.script:
                meta["script"] = os.path.basename(args.script)
                meta["phases"] = json.dumps(device.phases())
                meta["setpoint_gf"] = str(device.meta.get("setpoint_gf", 20.0))
            log = SessionLog(args.log, keys, metadata=meta)
        link = MasterLink(session, keys, on_message=log.record if log else None)
        t_wait = time.monotonic()
        while not link.slave_alive and time.monotonic() - t_wait < args.wait:
            time.sleep(0.01)
        if not link.slave_alive:
            raise ValueError(f"slave: no liveliness token on {keys.alive_slave} within {args.wait} s")
        viewer = None
        if args.view:
            from master.viewer import CatheterViewer
            viewer = CatheterViewer()
            print(f"meshcat viewer: {viewer.url()}", file=sys.stderr, flush=True)
        console = None
        if not args.no_console:
            from master.console import TerminalConsole
            console = TerminalConsole()
        app = MasterApp(link, device, renderer, console=console, viewer=viewer, rate_hz=args.rate)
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
        link.flush_inbound_events(float("inf"))
        rtt = np.array(link.rtt) * 1e6
        summary = {
            "servo_sent": link.servo_sent, "measured_received": link.stats.measured_received,
            "measured_gaps": link.stats.measured_gaps, "events": link.stats.events,
            "rtt_p50_us": float(np.percentile(rtt, 50)) if rtt.size else None,
            "rtt_p99_us": float(np.percentile(rtt, 99)) if rtt.size else None,
            "commands": [c for _, c in stats.commands], "overruns": stats.overruns,
            "slave_lost": link.slave_lost_count,
            "inbound_rejected": link.inbound.rejected,
            "slave_insecure": link.slave_insecure,
            "inbound_accepted": link.inbound.accepted,
            "slave_sessions": list(link.inbound.sessions_seen),
            "feedback_suspect_steps": stats.feedback_suspect_steps,
            "warnings": [w for _, w in stats.warnings],
            "steps": stats.steps,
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
