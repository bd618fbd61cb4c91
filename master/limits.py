"""The slave's published limits, as the master clamps its targets to them before sending.

The slave answers ``slave/config`` with its configuration; its ``limits`` say which targets it
accepts (handle travel in m, tip-angle range in rad, highest force target in N). A console that
sent past them would have every such target refused (and the watchdog would fire, as no valid
target arrives): the master clamps instead and says so once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SlaveLimits:
    """Accepted target ranges per mode: (low, high) in SI units (m, rad, N)."""

    handle: tuple[float, float]
    angle: tuple[float, float]
    force: tuple[float, float]

    @classmethod
    def from_config(cls, config: dict) -> "SlaveLimits":
        """From the ``slave/config`` answer; ValueError naming a missing or bad key."""
        lim = config.get("limits") if isinstance(config, dict) else None
        if not isinstance(lim, dict):
            raise ValueError("slave/config: no 'limits' in the slave's configuration")
        def get(key: str) -> float:
            v = lim.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"slave/config: limits.{key} missing or not a finite number ({v!r})")
            return float(v)
        out = cls(handle=(get("handle_min"), get("handle_max")), angle=(get("angle_min"), get("angle_max")),
                  force=(0.0, get("force_target_max")))
        for name in ("handle", "angle", "force"):
            lo, hi = getattr(out, name)
            if lo > hi:
                raise ValueError(f"slave/config: {name} limits inverted ({lo} > {hi})")
        return out

    def clamp(self, mode: str, value: float) -> float:
        """``value`` (SI) within the slave's range for ``mode``; ``hold`` passes through."""
        rng = getattr(self, mode, None) if mode in ("handle", "angle", "force") else None
        if rng is None:
            return value
        lo, hi = rng  # JSON carries floats exactly, so the slave compares against these very numbers
        return min(max(value, lo), hi)
