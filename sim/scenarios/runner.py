"""Closed loop, faster than real time: ``world.advance(t); core.tick(t)`` at the slave's rate.

A scripted master streams one target per tick (``target(t) -> (mode, value, compensation)``);
a recorder samples the ground truth next to the slave's published state at ``record_hz``.
Recorded columns (SI): t, true force magnitude, in_contact, handle, handle setpoint, true
tip angle, true free tip angle, tissue position, the slave's force estimate (and the frame
stamp it belongs to), its contact flag, its fed-back force, the tissue frequency
estimates (Kalman and direction-change), force mode on, and the strain sensor's tip angle.
"""
from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field

import numpy as np

from shared.contract.targets import Command, CommandKind, Mode, ServoTarget
from sim.world import World
from slave.core import SlaveCore

Target = Callable[[float], tuple[Mode, float, bool]]

COLUMNS = ("t", "force", "in_contact", "handle", "handle_setpoint", "tip_angle", "free_tip_angle",
           "tissue", "force_est", "force_est_stamp", "contact_est", "force_feedback", "freq_kf", "freq_dc",
           "mode_force", "strain_angle")


@dataclass
class Record:
    """Recorded columns as arrays (see the module docstring); ``events`` from the core."""

    data: dict[str, np.ndarray]
    events: list = field(default_factory=list)
    faults: list = field(default_factory=list)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    def window(self, t0: float, t1: float = math.inf) -> "Record":
        m = (self.data["t"] >= t0) & (self.data["t"] <= t1)
        return Record({k: v[m] for k, v in self.data.items()}, self.events, self.faults)


_WORLDS: ContextVar[list[World] | None] = ContextVar("closed_loop_worlds", default=None)


@contextmanager
def collect_worlds() -> Iterator[list[World]]:
    """The worlds of every :class:`ClosedLoop` built inside the block (a scenario's runs),
    e.g. to report their rod solves that found no equilibrium."""
    worlds: list[World] = []
    token = _WORLDS.set(worlds)
    try:
        yield worlds
    finally:
        _WORLDS.reset(token)


class ClosedLoop:
    """One world, one slave core, one scripted master."""

    def __init__(self, world: World, core: SlaveCore, record_hz: float = 100.0, verbose: bool = False) -> None:
        self.world = world
        self.core = core
        self.dt = core.config.period
        self.record_every = max(1, int(round(1.0 / (record_hz * self.dt))))
        self.verbose = verbose
        self.t = world.t
        self._seq = 0
        self._cseq = 0
        self._rows: list[tuple] = []
        self.events: list = []
        collected = _WORLDS.get()
        if collected is not None:
            collected.append(world)

    def command(self, kind: CommandKind) -> None:
        self._cseq += 1
        self.core.submit_command(Command(kind, self._cseq, self.t), self.t)

    def run(self, duration: float, target: Target | None, label: str = "") -> None:
        """Run ``duration`` s with targets from ``target`` (None: no targets are sent)."""
        n = int(round(duration / self.dt))
        report_every = max(1, n // 10)
        for k in range(n):
            self.t += self.dt
            self.world.advance(self.t)
            if target is not None:
                mode, value, comp = target(self.t)
                self._seq += 1
                self.core.submit_target(ServoTarget(mode, float(value), bool(comp), self._seq, self.t), self.t)
            state = self.core.tick(self.t)
            if k % self.record_every == 0:
                self._record(state)
            if self.verbose and k % report_every == 0 and k:
                print(f"  {label} t={self.t:.1f} s", file=sys.stderr, flush=True)
        self.events.extend(self.core.drain_events())

    def _record(self, st) -> None:
        tr = self.world.truth()
        est = self.core.force_estimator.last if self.core.force_estimator is not None else None
        tis = st.tissue
        self._rows.append((
            self.t, tr.force_magnitude, float(tr.in_contact), tr.handle, st.handle_setpoint, tr.tip[2],
            tr.free_tip_angle, tr.tissue_position,
            est.force if est is not None and est.valid else math.nan,
            est.stamp if est is not None else math.nan,
            float(st.contact), st.force_feedback if st.force_feedback is not None else math.nan,
            tis.frequency_hz if tis is not None else math.nan,
            tis.frequency_dc_hz if tis is not None and tis.frequency_dc_hz is not None else math.nan,
            float(st.mode == Mode.FORCE.value),
            st.strain_angle if st.strain_angle is not None else math.nan,
        ))

    def record(self) -> Record:
        arr = np.asarray(self._rows, float) if self._rows else np.zeros((0, len(COLUMNS)))
        return Record({c: arr[:, i] for i, c in enumerate(COLUMNS)}, list(self.events),
                      list(self.core.faults))
