"""Operator input devices behind one interface.

``InputDevice``: ``poll(now) -> list[Action]`` (``now``: s since the session started),
``feedback(cue)`` (render force feedback; devices without actuators ignore it),
``finished`` and ``close()``.

- :class:`KeyboardInput`: single keys from a terminal file descriptor (cbreak mode).
- :class:`ScriptedSession`: a TOML file of timed targets and commands (gf/deg/mm in the
  file, as a clinician writes them; SI after loading), with linear ramps.
- :class:`SerialKnob`: a 1-DOF knob/haptic device over pyserial. Line protocol, ASCII:
  device → master ``POS <mm>`` (knob position), ``BTN <name>`` (enable, disable, estop,
  reset, clutch, comp, mode-<name>); master → device ``FF <command> <band> <pulse 0|1>``
  (the rendered force-feedback command, see :mod:`master.feedback`).
"""
from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

from master.feedback import Cue
from master.operator import COMMANDS, MODES, Action
from shared.units import GF, MM


@runtime_checkable
class InputDevice(Protocol):
    finished: bool

    def poll(self, now: float) -> list[Action]: ...

    def feedback(self, cue: Cue) -> None: ...

    def close(self) -> None: ...


# ------------------------------------------------------------------------------- keyboard
KEYMAP: dict[str, Action] = {
    "1": Action("mode", "hold"), "2": Action("mode", "angle"), "3": Action("mode", "force"),
    "4": Action("mode", "handle"),
    "+": Action("nudge", 1), "=": Action("nudge", 1), "-": Action("nudge", -1),
    "\x1b[A": Action("nudge", 1), "\x1b[B": Action("nudge", -1),
    "m": Action("compensation"), "c": Action("clutch"),
    "e": Action("command", "enable"), "d": Action("command", "disable"),
    " ": Action("command", "estop"), "r": Action("command", "reset"),
    "q": Action("quit"),
}
"""Keys: 1-4 mode (hold/angle/force/handle), +/- or ↑/↓ target, m motion compensation,
c clutch, e enable, d disable, SPACE e-stop, r reset fault, q quit."""


def parse_keys(data: str) -> list[Action]:
    """Key bytes (as text) → actions; arrow escape sequences are one key; unknown keys ignored."""
    out = []
    i = 0
    while i < len(data):
        if data.startswith("\x1b[", i) and i + 2 < len(data):
            seq = data[i:i + 3]
            i += 3
        else:
            seq = data[i]
            i += 1
        act = KEYMAP.get(seq) or KEYMAP.get(seq.lower())
        if act is not None:
            out.append(act)
    return out


class KeyboardInput:
    """Keys from ``fd`` (a terminal in cbreak mode, or a pipe); non-blocking."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        os.set_blocking(fd, False)
        self.finished = False

    def poll(self, now: float) -> list[Action]:
        try:
            data = os.read(self.fd, 1024)
        except BlockingIOError:
            return []
        except OSError:
            self.finished = True
            return []
        if not data:
            self.finished = True
            return []
        return parse_keys(data.decode("utf-8", "replace"))

    def feedback(self, cue: Cue) -> None:
        pass

    def close(self) -> None:
        pass


# ------------------------------------------------------------------------------- script
_UNIT = {"value_gf": ("force", GF), "value_deg": ("angle", math.pi / 180.0), "value_mm": ("handle", MM),
         "value": (None, 1.0)}


@dataclass(frozen=True)
class Step:
    at: float
    """s from the start"""
    actions: tuple[Action, ...]
    ramp_s: float = 0.0
    target: tuple[str, float] | None = None
    """(mode, SI value) reached at ``at + ramp_s``"""
    label: str | None = None


def load_script(path: str | Path) -> tuple[list[Step], float, dict]:
    """Parse a session TOML: ``end`` (s), ``[[step]]`` tables with ``at`` (s) and any of
    ``command``, ``mode``, ``value_gf``/``value_deg``/``value_mm``/``value`` (SI),
    ``ramp_s``, ``motion_compensation``, ``clutch``, ``label``. Returns (steps, end, meta)."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"script: {p}: {exc}") from None
    steps = []
    last_at = -math.inf
    for i, st in enumerate(doc.get("step", [])):
        where = f"script: {p.name} step {i + 1}"
        known = {"at", "command", "mode", "ramp_s", "motion_compensation", "clutch", "label", *_UNIT}
        unknown = set(st) - known
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}")
        at = st.get("at")
        if not isinstance(at, (int, float)) or not math.isfinite(at) or at < 0:
            raise ValueError(f"{where}: 'at' must be a time >= 0 s")
        if at < last_at:
            raise ValueError(f"{where}: steps must be in time order")
        last_at = at
        acts: list[Action] = []
        if "command" in st:
            if st["command"] not in COMMANDS:
                raise ValueError(f"{where}: command must be one of {COMMANDS}")
            acts.append(Action("command", st["command"]))
        if "mode" in st:
            if st["mode"] not in MODES:
                raise ValueError(f"{where}: mode must be one of {MODES}")
            acts.append(Action("mode", st["mode"]))
        if "motion_compensation" in st:
            acts.append(Action("compensation", bool(st["motion_compensation"])))
        if "clutch" in st:
            acts.append(Action("clutch", bool(st["clutch"])))
        target = None
        values = [k for k in _UNIT if k in st]
        if len(values) > 1:
            raise ValueError(f"{where}: give one value key, not {values}")
        if values:
            mode, scale = _UNIT[values[0]]
            mode = mode or st.get("mode")
            if mode is None or mode == "hold":
                raise ValueError(f"{where}: 'value' needs a mode (angle/force/handle)")
            v = st[values[0]]
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{where}: {values[0]} must be a number")
            target = (mode, float(v) * scale)
        ramp = float(st.get("ramp_s", 0.0))
        if ramp < 0:
            raise ValueError(f"{where}: ramp_s must be >= 0")
        steps.append(Step(at=float(at), actions=tuple(acts), ramp_s=ramp, target=target, label=st.get("label")))
    end = float(doc.get("end", (steps[-1].at + steps[-1].ramp_s + 1.0) if steps else 0.0))
    if not steps:
        raise ValueError(f"script: {p.name} has no [[step]]")
    meta = {k: v for k, v in doc.items() if k not in ("step", "end")}
    return steps, end, meta


class ScriptedSession:
    """Replays a session script; ``time_scale`` stretches (>1) or compresses its timeline."""

    def __init__(self, path: str | Path, time_scale: float = 1.0) -> None:
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ValueError(f"time_scale: must be > 0, got {time_scale!r}")
        steps, end, self.meta = load_script(path)
        self.steps = [Step(s.at * time_scale, s.actions, s.ramp_s * time_scale, s.target, s.label) for s in steps]
        self.end = end * time_scale
        self._next = 0
        self._ramps: list[tuple[float, float, str, float, float | None]] = []  # t0, t1, mode, v1, v0
        self._current: dict[str, float] = {}
        self.finished = False

    def phases(self) -> list[dict]:
        """Labelled steps as ``{"label", "t"}`` (s): windows for the report."""
        return [{"label": s.label, "t": s.at} for s in self.steps if s.label]

    def poll(self, now: float) -> list[Action]:
        out: list[Action] = []
        while self._next < len(self.steps) and self.steps[self._next].at <= now:
            st = self.steps[self._next]
            self._next += 1
            out.extend(st.actions)
            if st.target is not None:
                mode, v1 = st.target
                if st.ramp_s > 0:
                    self._ramps.append((st.at, st.at + st.ramp_s, mode, v1, self._current.get(mode)))
                else:
                    out.append(Action("set", v1, mode=mode))
                    self._current[mode] = v1
        still = []
        for t0, t1, mode, v1, v0 in self._ramps:
            start = v0 if v0 is not None else 0.0
            frac = min(max((now - t0) / (t1 - t0), 0.0), 1.0)
            v = start + frac * (v1 - start)
            out.append(Action("set", v, mode=mode))
            self._current[mode] = v
            if frac < 1.0:
                still.append((t0, t1, mode, v1, v0))
        self._ramps = still
        if now >= self.end:
            self.finished = True
        return out

    def feedback(self, cue: Cue) -> None:
        pass

    def close(self) -> None:
        pass


# ------------------------------------------------------------------------------- serial knob
@dataclass(frozen=True)
class KnobMapping:
    """Knob travel → target, per mode: target = origin + scale · (knob_mm − knob_origin_mm)."""

    angle_per_mm: float = math.radians(5.0)
    force_per_mm: float = 2.0 * GF
    handle_per_mm: float = 1.0 * MM


class SerialKnob:
    """A 1-DOF knob/haptic device on a serial port (pyserial ``serial_for_url`` URL or path)."""

    def __init__(self, port: str, baud: int = 115200, mapping: KnobMapping = KnobMapping(),
                 mode_of=lambda: "handle", value_of=lambda mode: 0.0) -> None:
        import serial
        try:
            self._ser = serial.serial_for_url(port, baudrate=baud, timeout=0, write_timeout=0.05)
        except (serial.SerialException, ValueError) as exc:
            raise ValueError(f"port: cannot open knob {port!r}: {exc}") from None
        self.mapping = mapping
        self._mode_of = mode_of
        self._value_of = value_of
        self._buf = b""
        self._ref: tuple[float, float, str] | None = None  # knob mm, target value, mode at engagement
        self._clutched = False
        self.position_mm: float | None = None
        self.finished = False
        self.sent = 0

    def _scale(self, mode: str) -> float | None:
        return {"angle": self.mapping.angle_per_mm, "force": self.mapping.force_per_mm,
                "handle": self.mapping.handle_per_mm}.get(mode)

    def poll(self, now: float) -> list[Action]:
        import serial
        try:
            self._buf += self._ser.read(4096)
        except serial.SerialException:
            self.finished = True
            return []
        out: list[Action] = []
        *lines, self._buf = self._buf.split(b"\n")
        for raw in lines:
            parts = raw.decode("ascii", "replace").strip().split()
            if len(parts) != 2:
                continue
            tag, arg = parts
            if tag == "POS":
                try:
                    mm = float(arg)
                except ValueError:
                    continue
                if not math.isfinite(mm):
                    continue
                self.position_mm = mm
                out.extend(self._position_action(mm))
            elif tag == "BTN":
                if arg in COMMANDS:
                    out.append(Action("command", arg))
                elif arg == "clutch":
                    self._clutched = not self._clutched
                    self._ref = None  # re-reference when the clutch is released
                    out.append(Action("clutch", self._clutched))
                elif arg == "comp":
                    out.append(Action("compensation"))
                elif arg.startswith("mode-") and arg[5:] in MODES:
                    self._ref = None
                    out.append(Action("mode", arg[5:]))
        return out

    def _position_action(self, mm: float) -> list[Action]:
        mode = self._mode_of()
        scale = self._scale(mode)
        if scale is None or self._clutched:
            return []
        if self._ref is None or self._ref[2] != mode:
            self._ref = (mm, self._value_of(mode), mode)
            return []
        knob0, value0, _ = self._ref
        return [Action("set", value0 + scale * (mm - knob0), mode=mode)]

    def feedback(self, cue: Cue) -> None:
        import serial
        line = f"FF {cue.command:.5f} {cue.band or 'none'} {int(cue.pulse)}\n".encode()
        try:
            self._ser.write(line)
            self.sent += 1
        except serial.SerialTimeoutException:
            pass  # a slow device misses one update; the next one carries the newest force
        except serial.SerialException:
            self.finished = True

    def close(self) -> None:
        self._ser.close()
