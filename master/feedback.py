"""Force feedback rendering: slave force (N) → what the operator's device should render.

Scaling (``gain``, device units per N), saturation (``limit``, device units; a haptic knob
must never be driven past its safe torque), and band cues: ``excessive`` asks for a pulse
(vibration), ``insufficient`` for none, and the cue says when the force is stale (no
feedback for ``stale_after`` s → zero output: a frozen force is worse than none).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from shared.bands import band_of


@dataclass(frozen=True)
class Cue:
    command: float
    """Device output (device units, within ±limit)."""
    force: float
    """The slave's force, N (0 when stale)."""
    band: str | None
    saturated: bool
    pulse: bool
    """Band cue: vibrate/flash (excessive force)."""
    stale: bool


@dataclass(frozen=True)
class FeedbackRenderer:
    gain: float = 1.0
    """Device units per newton."""
    limit: float = 1.0
    """Saturation, device units."""
    stale_after: float = 0.2
    """s without feedback → output 0."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain >= 0):
            raise ValueError(f"gain: must be finite and >= 0, got {self.gain!r}")
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise ValueError(f"limit: must be finite and > 0, got {self.limit!r}")

    def render(self, force: float | None, age: float | None) -> Cue:
        """``force``: N from ``slave/feedback``; ``age``: s since it arrived (None = never)."""
        stale = force is None or age is None or age > self.stale_after or not math.isfinite(force)
        f = 0.0 if stale else float(force)
        raw = self.gain * f
        cmd = max(-self.limit, min(self.limit, raw))
        band = None if stale else band_of(f)
        return Cue(command=cmd, force=f, band=band, saturated=abs(raw) > self.limit, pulse=band == "excessive",
                   stale=stale)
