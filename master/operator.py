"""What the operator asks for: mode, per-mode targets, motion compensation, clutch, commands.

Input devices (``master.inputs``) turn keys, script lines or knob turns into :class:`Action`;
:func:`apply` folds an action into an :class:`OperatorState` (pure) and returns any discrete
command to send. Targets are SI (rad, N, m) and kept within the contract's wire ranges, so
whatever the device does, the master never sends a target the slave must reject as malformed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from shared.contract.messages import MAX_ANGLE, MAX_FORCE, MAX_HANDLE
from shared.units import GF, MM

MODES = ("hold", "angle", "force", "handle")
COMMANDS = ("enable", "disable", "estop", "reset")
STEP = {"angle": math.radians(2.0), "force": 2.0 * GF, "handle": 0.5 * MM}
"""One nudge (key press) per mode: 2°, 2 gf, 0.5 mm."""
RANGE = {"angle": (-MAX_ANGLE, MAX_ANGLE), "force": (0.0, 60.0 * GF), "handle": (0.0, min(MAX_HANDLE, 21.0 * MM))}
assert RANGE["force"][1] <= MAX_FORCE


@dataclass(frozen=True)
class Action:
    """``kind``: ``mode`` (value: a mode name), ``set`` (value: SI target for ``mode`` or the
    current mode), ``nudge`` (value: ±steps), ``compensation`` (value: bool or None = toggle),
    ``clutch`` (bool or None = toggle), ``command`` (value: enable/disable/estop/reset), ``quit``."""

    kind: str
    value: object = None
    mode: str | None = None


@dataclass(frozen=True)
class OperatorState:
    mode: str = "hold"
    angle: float = 0.0
    """rad"""
    force: float = 20.0 * GF
    """N"""
    handle: float = 0.0
    """m"""
    motion_compensation: bool = False
    clutch: bool = False
    quit: bool = False

    @property
    def value(self) -> float:
        return 0.0 if self.mode == "hold" else float(getattr(self, self.mode))


def _clamp(mode: str, value: float) -> float:
    lo, hi = RANGE[mode]
    if not math.isfinite(value):
        raise ValueError(f"value: {mode} target must be finite, got {value!r}")
    return min(max(value, lo), hi)


def apply(state: OperatorState, action: Action) -> tuple[OperatorState, str | None]:
    """New state and the command to send (or None)."""
    k = action.kind
    if k == "mode":
        if action.value not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {action.value!r}")
        return replace(state, mode=str(action.value)), None
    if k == "set":
        mode = action.mode or state.mode
        if mode not in STEP:
            raise ValueError(f"mode: cannot set a target in {mode!r}")
        return replace(state, **{mode: _clamp(mode, float(action.value))}), None
    if k == "nudge":
        if state.mode not in STEP or state.clutch:
            return state, None  # nothing to nudge in hold; the clutch decouples the input
        v = getattr(state, state.mode) + float(action.value) * STEP[state.mode]
        return replace(state, **{state.mode: _clamp(state.mode, v)}), None
    if k == "compensation":
        on = (not state.motion_compensation) if action.value is None else bool(action.value)
        return replace(state, motion_compensation=on), None
    if k == "clutch":
        on = (not state.clutch) if action.value is None else bool(action.value)
        return replace(state, clutch=on), None
    if k == "command":
        if action.value not in COMMANDS:
            raise ValueError(f"command: expected one of {COMMANDS}, got {action.value!r}")
        return state, str(action.value)
    if k == "quit":
        return replace(state, quit=True), None
    raise ValueError(f"action: unknown kind {k!r}")
