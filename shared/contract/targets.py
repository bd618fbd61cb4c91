"""Validated operator inputs, as the slave's core receives them.

The transport layer (``shared.contract`` messages + validation) turns raw ``master/servo``
and ``master/command`` payloads into these objects only after every check passed (schema,
types, finite numbers, ranges, age, sequence). The slave's core acts on nothing else.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class Mode(str, Enum):
    """What ``ServoTarget.value`` means."""

    HOLD = "hold"      # keep the handle where it is; value ignored
    ANGLE = "angle"    # free-space tip angle target, rad
    FORCE = "force"    # contact-force magnitude target, N
    HANDLE = "handle"  # direct handle (knob) displacement target, m


class CommandKind(str, Enum):
    ENABLE = "enable"
    DISABLE = "disable"
    ESTOP = "estop"
    RESET = "reset"


@dataclass(frozen=True)
class ServoTarget:
    """One streamed target from ``master/servo``."""

    mode: Mode
    value: float
    motion_compensation: bool
    seq: int
    stamp: float
    """Sender's clock, s."""
    lease: str | None = None
    """The sender's lease holder id (None: the sender holds no lease)."""


@dataclass(frozen=True)
class Command:
    """One discrete command from ``master/command``."""

    command: CommandKind
    seq: int
    stamp: float
    lease: str | None = None
