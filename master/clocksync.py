"""The master's clock relative to the slave's, from the lease exchange (NTP-style).

One lease request/reply is one sample: the master sends at ``t0`` (its clock), the slave answers
at ``t1`` (the slave's clock), the reply arrives at ``t3`` (the master's clock). With the slave's
receive and send times equal (it answers inside the query callback), NTP's formulas become

    offset = ((t0 - t1) + (t3 - t1)) / 2     # the master's clock minus the slave's, s
    rtt    = t3 - t0                          # the link's round trip, s

The offset is exact when the two directions take equally long; its error is at most half the
round trip otherwise, so :class:`ClockFilter` keeps the recent sample with the shortest round
trip (NTP's clock filter). Pure: times in, estimates out.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class ClockSample:
    offset: float
    """The master's clock minus the slave's, s."""
    rtt: float
    """Round trip of the exchange, s."""


def clock_sample(t0: float, t1: float, t3: float) -> ClockSample:
    """One exchange's estimate (see the module docstring); ValueError for times out of order."""
    if not all(math.isfinite(v) for v in (t0, t1, t3)):
        raise ValueError("clock_sample: times must be finite")
    if t3 < t0:
        raise ValueError(f"clock_sample: reply received before the request was sent ({t3} < {t0})")
    return ClockSample(offset=((t0 - t1) + (t3 - t1)) / 2.0, rtt=t3 - t0)


class ClockFilter:
    """The shortest-round-trip sample among the last ``window`` ones."""

    def __init__(self, window: int = 8) -> None:
        if window < 1:
            raise ValueError(f"window: must be >= 1, got {window}")
        self._samples: deque[ClockSample] = deque(maxlen=window)

    def add(self, sample: ClockSample) -> ClockSample:
        self._samples.append(sample)
        return self.best()

    def best(self) -> ClockSample | None:
        return min(self._samples, key=lambda s: s.rtt) if self._samples else None
