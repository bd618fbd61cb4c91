"""Fixed-rate real-time runner for the slave's tick.

``RateLoop(rate_hz, tick)`` calls ``tick(now)`` at absolute deadlines ``t0 + k/rate`` on the
monotonic clock (no drift: a late tick does not push the next deadline), sleeping with
``time.sleep`` for the bulk of the wait and spinning the last ``spin`` seconds for precision.
It records every start-to-start period, so jitter (|period - nominal|) percentiles and the
share of overruns (a tick that finished after the next deadline) are available as
``LoopStats``. Ticks missed after an overrun are skipped, not bunched.

``recent_stats()`` gives the same figures over the last ``RECENT`` ticks and may be called from
another thread while the loop runs (it copies a fixed ring buffer, never the growing history),
so a process can publish its loop statistics without the loop thread computing percentiles.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

RECENT = 1024
"""Ticks in the ring buffer of ``RateLoop.recent_stats``."""


@dataclass(frozen=True)
class LoopStats:
    """Timing of a RateLoop run (seconds unless named otherwise)."""

    rate_hz: float
    ticks: int
    overruns: int
    """Ticks whose work ended after the next deadline."""
    skipped: int
    """Deadlines dropped because a tick ran past them."""
    period_mean: float
    jitter_p50_us: float
    jitter_p99_us: float
    jitter_max_us: float
    work_p99_us: float
    """99th percentile of the time spent inside tick()."""

    @property
    def overrun_share(self) -> float:
        return self.overruns / self.ticks if self.ticks else 0.0

    def to_dict(self) -> dict[str, float]:
        return {"rate_hz": self.rate_hz, "ticks": self.ticks, "overruns": self.overruns,
                "overrun_share": self.overrun_share, "skipped": self.skipped,
                "period_mean_s": self.period_mean, "jitter_p50_us": self.jitter_p50_us,
                "jitter_p99_us": self.jitter_p99_us, "jitter_max_us": self.jitter_max_us,
                "work_p99_us": self.work_p99_us}


class RateLoop:
    """Run ``tick(now)`` at ``rate_hz`` on ``clock`` (default ``time.monotonic``)."""

    def __init__(self, rate_hz: float, tick: Callable[[float], object], *,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 spin: float = 0.0004, history: int = 100_000) -> None:
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: expected a positive finite number, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self._tick = tick
        self._clock = clock
        self._sleep = sleep
        self._spin = spin
        self._stop = threading.Event()
        self._periods: deque[float] = deque(maxlen=history)
        self._work: deque[float] = deque(maxlen=history)
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0
        self._ring = np.full((2, RECENT), np.nan)  # rows: period, work (s)

    def stop(self) -> None:
        """Ask a running ``run`` to return after the current tick (thread-safe)."""
        self._stop.set()

    def run(self, duration: float | None = None, max_ticks: int | None = None) -> LoopStats:
        """Tick until ``stop()``, ``duration`` seconds or ``max_ticks`` ticks, then return stats."""
        self._stop.clear()
        t0 = self._clock()
        deadline = t0
        last_start: float | None = None
        while not self._stop.is_set():
            if max_ticks is not None and self.ticks >= max_ticks:
                break
            if duration is not None and deadline - t0 >= duration:
                break
            self._wait_until(deadline)
            start = self._clock()
            i = self.ticks % RECENT
            if last_start is not None:
                self._periods.append(start - last_start)
                self._ring[0, i] = start - last_start
            last_start = start
            self._tick(start)
            end = self._clock()
            self._work.append(end - start)
            self._ring[1, i] = end - start
            self.ticks += 1
            deadline += self.period
            if end > deadline:
                self.overruns += 1
                missed = math.floor((end - deadline) / self.period)
                if missed > 0:
                    self.skipped += missed
                    deadline += missed * self.period
        return self.stats()

    def stats(self) -> LoopStats:
        periods = np.asarray(self._periods, dtype=float)
        jitter = np.abs(periods - self.period) * 1e6 if periods.size else np.zeros(1)
        work = np.asarray(self._work, dtype=float) * 1e6 if self._work else np.zeros(1)
        return LoopStats(
            rate_hz=self.rate_hz, ticks=self.ticks, overruns=self.overruns, skipped=self.skipped,
            period_mean=float(periods.mean()) if periods.size else float("nan"),
            jitter_p50_us=float(np.percentile(jitter, 50)),
            jitter_p99_us=float(np.percentile(jitter, 99)),
            jitter_max_us=float(jitter.max()),
            work_p99_us=float(np.percentile(work, 99)),
        )

    def recent_stats(self) -> dict[str, float | int]:
        """Jitter and work percentiles (µs) over the last ``RECENT`` ticks, with the run's
        tick, overrun and skip counts; safe to call from another thread."""
        ring = self._ring.copy()
        per = ring[0][np.isfinite(ring[0])]
        work = ring[1][np.isfinite(ring[1])]
        jit = np.abs(per - self.period) * 1e6
        out: dict[str, float | int] = {"rate_hz": self.rate_hz, "ticks": self.ticks, "overruns": self.overruns,
                                       "skipped": self.skipped}
        for name, arr in (("jitter", jit), ("work", work * 1e6)):
            out[f"{name}_p50_us"] = float(np.percentile(arr, 50)) if arr.size else None
            out[f"{name}_p99_us"] = float(np.percentile(arr, 99)) if arr.size else None
            out[f"{name}_max_us"] = float(arr.max()) if arr.size else None
        return out

    def _wait_until(self, deadline: float) -> None:
        remaining = deadline - self._clock()
        if remaining > self._spin:
            self._sleep(remaining - self._spin)
        while self._clock() < deadline:
            pass
