"""The operator console in a terminal: live force gauge with the bands, tip angle, handle,
mode, tissue frequency, faults, link latency, and the key help.

:func:`render_screen` is pure (state → lines); :class:`TerminalConsole` draws it with ANSI
escapes (no curses: it works on any VT100 terminal, tmux and a pty) and restores the terminal.
"""
from __future__ import annotations

import math
import os
import sys
import termios
import tty

from shared.bands import EXCESSIVE_GF, INSUFFICIENT_GF, band_of
from master.operator import OperatorState
from shared.units import GF

GAUGE_MAX_GF = 60.0
GAUGE_WIDTH = 60
HELP = ("keys: 1 hold 2 angle 3 force 4 handle | +/- or arrows target | m motion comp | c clutch | "
        "e enable d disable SPACE e-stop r reset | q quit")


def gauge(force_gf: float | None, width: int = GAUGE_WIDTH, max_gf: float = GAUGE_MAX_GF) -> str:
    """``[.....|====#....|.....]``: the filled part up to the force; band edges marked ``|``."""
    cells = []
    fill = 0 if force_gf is None or not math.isfinite(force_gf) else round(min(max(force_gf, 0.0), max_gf) / max_gf * width)
    edges = {round(INSUFFICIENT_GF / max_gf * width), round(EXCESSIVE_GF / max_gf * width)}
    for i in range(width):
        if i in edges:
            cells.append("|")
        elif i < fill:
            cells.append("#")
        else:
            cells.append(".")
    return "[" + "".join(cells) + "]"


def _fmt(v, fmt: str, scale: float = 1.0, none: str = "--") -> str:
    return none if v is None else format(v * scale, fmt)


def inbound_line(rejected: dict[str, dict[str, int]]) -> str:
    """``inbound rejected 15404: slave/feedback 10000 (foreign_publisher 9000, schema 1000) …``"""
    total = sum(sum(r.values()) for r in rejected.values())
    parts = []
    for channel, reasons in sorted(rejected.items(), key=lambda kv: -sum(kv[1].values())):
        top = sorted(reasons.items(), key=lambda kv: -kv[1])
        parts.append(f"{channel} {sum(reasons.values())} (" + ", ".join(f"{r} {n}" for r, n in top[:3]) + ")")
    return f"inbound rejected {total}: " + "; ".join(parts) if total else "inbound rejected 0"


def render_screen(op: OperatorState, snapshot: dict, latency: float | None, slave_alive: bool,
                  events: list[dict] | None = None, inbound: dict[str, dict[str, int]] | None = None,
                  feedback_suspect: bool = False, slave_insecure: str | None = None,
                  notices: list[str] | None = None, refusals: dict[str, int] | None = None) -> list[str]:
    """Console lines from the operator state and the newest slave messages (SI → mm/deg/gf);
    ``inbound``: the ``slave/*`` messages the master dropped, channel → reason → count;
    ``notices``: the master's own (a clamped target); ``refusals``: what the slave refused of
    ours, per cause → count (one line, however many targets it refused)."""
    m = snapshot.get("measured") or {}
    fb = snapshot.get("feedback") or {}
    force = fb.get("force")
    force_gf = force / GF if force is not None else None
    band = fb.get("band") or band_of(force)
    tip = m.get("tip")
    target = {"hold": "--", "angle": f"{math.degrees(op.angle):6.1f} deg", "force": f"{op.force / GF:6.1f} gf",
              "handle": f"{op.handle * 1e3:6.2f} mm"}[op.mode]
    lines = [
        f"catheter console   slave {'ALIVE' if slave_alive else 'LOST'}   link rtt "
        f"{_fmt(latency, '.2f', 1e3)} ms",
        f"force {_fmt(force_gf, '6.1f')} gf {gauge(force_gf)} {(band or 'no force').upper()}",
        f"      0 gf{' ' * round(INSUFFICIENT_GF / GAUGE_MAX_GF * GAUGE_WIDTH - 4)}15"
        f"{' ' * round((EXCESSIVE_GF - INSUFFICIENT_GF) / GAUGE_MAX_GF * GAUGE_WIDTH - 2)}35"
        f"{' ' * round((GAUGE_MAX_GF - EXCESSIVE_GF) / GAUGE_MAX_GF * GAUGE_WIDTH - 2)}60",
        f"estimated {_fmt(m.get('force_estimate'), '6.1f', 1 / GF)} gf   measured "
        f"{_fmt(m.get('force_measured'), '6.1f', 1 / GF)} gf   contact {'yes' if m.get('contact') else 'no'}",
        f"tip angle {_fmt(tip[2] if tip else None, '6.1f', 180 / math.pi)} deg   handle "
        f"{_fmt(m.get('handle'), '6.2f', 1e3)} mm (setpoint {_fmt(m.get('handle_setpoint'), '6.2f', 1e3)} mm)",
        f"state {m.get('operating_state', '--')}   homed {'yes' if m.get('is_homed') else 'no'}   busy "
        f"{'yes' if m.get('is_busy') else 'no'}   commanded by {m.get('lease_holder') or '--'}",
        f"slave mode {m.get('mode', '--'):7s} enabled {'yes' if m.get('enabled') else 'no '}   "
        f"operator mode {op.mode:7s} target {target}   motion comp {'ON' if op.motion_compensation else 'off'}"
        f"   clutch {'ENGAGED' if op.clutch else 'off'}",
        f"tissue frequency {_fmt(m.get('tissue_frequency'), '5.2f')} Hz   rejected {m.get('rejected', 0)}",
        f"faults: {', '.join(m.get('faults') or []) or 'none'}",
    ]
    if inbound is not None:
        lines.append(inbound_line(inbound)[:160])
    if slave_insecure:
        lines.append(f"WARNING: the slave runs INSECURE: {slave_insecure}"[:160])
    if feedback_suspect:
        lines.append("WARNING: burst of invalid slave/feedback: force feedback zeroed (treated as stale)")
    if notices:
        lines.append("note: " + notices[-1][:100])
    if refusals:
        cause, n = max(refusals.items(), key=lambda kv: kv[1])
        more = f" (+{len(refusals) - 1} other causes)" if len(refusals) > 1 else ""
        lines.append(f"slave refused {sum(refusals.values())}: {cause} x{n}{more}"[:110])
    if events:
        lines.append("last event: " + f"{events[-1].get('kind')}: {events[-1].get('reason')}"[:100])
    lines.append(HELP)
    return lines


def choose_catheter(ids: list[str], in_fd: int, out) -> str:
    """Ask on the terminal which of ``ids`` to attach to (keys 1-9); 'q' gives up (ValueError)."""
    shown = ids[:9]
    out.write("live catheters:\n" + "".join(f"  {i + 1}  {cid}\n" for i, cid in enumerate(shown))
              + f"press 1-{len(shown)} to attach, q to quit\n")
    out.flush()
    saved = termios.tcgetattr(in_fd)
    try:
        tty.setcbreak(in_fd)
        while True:
            key = os.read(in_fd, 1).decode(errors="replace")
            if key in ("q", "Q", ""):
                raise ValueError("slave: no catheter chosen")
            if key.isdigit() and 1 <= int(key) <= len(shown):
                return shown[int(key) - 1]
    finally:
        termios.tcsetattr(in_fd, termios.TCSADRAIN, saved)


class TerminalConsole:
    """Draws the screen on a terminal; puts stdin in cbreak mode while open (if it is a tty)."""

    def __init__(self, out=None, in_fd: int | None = None) -> None:
        self.out = out or sys.stdout
        self.in_fd = sys.stdin.fileno() if in_fd is None else in_fd
        self._saved = None
        if os.isatty(self.in_fd):
            self._saved = termios.tcgetattr(self.in_fd)
            tty.setcbreak(self.in_fd)
        self.out.write("\x1b[?25l\x1b[2J")

    def draw(self, lines: list[str]) -> None:
        self.out.write("\x1b[H" + "".join(f"{line}\x1b[K\n" for line in lines) + "\x1b[J")
        self.out.flush()

    def close(self) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.in_fd, termios.TCSADRAIN, self._saved)
            self._saved = None
        self.out.write("\x1b[?25h\n")
        self.out.flush()
