"""Where the tissue wall stands: the calibration session's walls and the scenarios', in one place.

A wall is a flat surface whose rest point sits at the bench's tissue x and at height ``y_mm``,
with its outward normal −y turned by ``tilt_deg`` (counter-clockwise, degrees). The
calibration presses on ``CALIBRATION_WALLS`` (and on head-on walls placed relative to the free
tip, ``sim.calibration_session``); the scenarios run on ``SCENARIO_WALLS`` and the
out-of-sample check on ``HELD_OUT_WALLS``. No wall of one set is a wall of the other
(``tests/test_calibration_pipeline.py`` checks it), so the closed-loop figures are earned on
walls the calibration never touched. The session's head-on samples are no scenario walls
either: each faces the free tip head-on (its normal within 25° of the tip axis reversed),
where the scenarios' walls lie across the tip's path (normal near −y).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Wall:
    """A still wall: rest height (mm) and tilt of its normal from −y (degrees)."""

    y_mm: float
    tilt_deg: float = 0.0

    def normal(self) -> tuple[float, float]:
        """Unit outward normal (toward the catheter)."""
        a = math.radians(self.tilt_deg) - math.pi / 2
        return (math.cos(a), math.sin(a))

    def overrides(self, x: float) -> dict:
        """Bench overrides (``sim.config.with_overrides``) placing this wall, rest point at ``x`` (m)."""
        return {"tissue.point": [float(x), self.y_mm * 1e-3], "tissue.normal": list(self.normal())}

    def same_as(self, other: "Wall", tol_mm: float = 1.0, tol_deg: float = 2.0) -> bool:
        """True when the two walls are within ``tol_mm`` in height and ``tol_deg`` in tilt."""
        return abs(self.y_mm - other.y_mm) <= tol_mm and abs(self.tilt_deg - other.tilt_deg) <= tol_deg


CALIBRATION_WALLS: tuple[Wall, ...] = (Wall(21.0, 12.0), Wall(33.0, -12.0), Wall(38.0, 5.0))
"""The session's sliding presses (wall friction, PRB rows under lateral load): low and tilted one
way, high and tilted the other, and near the top of the knob's reach."""

SCENARIO_WALLS: dict[str, Wall] = {
    "static-wall": Wall(26.0, 0.0),
    "moving-wall": Wall(26.0, 0.0),
    "freq-step": Wall(26.0, 0.0),
    "cardiac": Wall(26.0, 0.0),
}
"""Each scenario's default wall (its ``wall_y_mm`` and ``tissue.tilt_deg`` settings) on a
bench without a wall of its own in :data:`BENCH_WALLS`."""

BENCH_WALLS: dict[str, Wall] = {"worn": Wall(16.0, 0.0)}
"""The scenarios' still wall on a named bench (``sim.config.BENCHES``) whose catheter cannot
reach the must-hold forces on :data:`SCENARIO_WALLS`; the wall moves, the plant does not.

``worn``: its play and wear eat the knob's range (it bends to ~63° where the default passes
90°, Fig. 6.19), so the knob's full travel gives at most 19.9 gf on the 26-mm wall, below the
25-gf static setpoint. Lower walls meet a less bent tip and give more: 24.4 gf at 21 mm,
27.0 at 18 mm, 28.7 at 16 mm (``bench/robustness.py``'s ``reach_gf``). The wall stands at the
highest of these whose reach is at least 15 % above 25 gf: force control near the knob's stop
settles only as fast as the creep lets it (on the 18-mm wall the 25-gf run still stood 0.9 gf
short after its 8 s)."""


def scenario_wall(scenario: str, bench: str = "default") -> Wall:
    """The still wall ``scenario`` runs on by default on the named ``bench``."""
    return BENCH_WALLS.get(bench, SCENARIO_WALLS[scenario])


HELD_OUT_WALLS: tuple[Wall, ...] = (Wall(24.0, 0.0), Wall(27.5, 8.0), Wall(29.0, -7.0))
"""The three further walls the out-of-sample static-wall check runs on."""


def rotate(v, angle: float) -> np.ndarray:
    """``v`` (2,) turned by ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def overlapping(a: tuple[Wall, ...], b: tuple[Wall, ...]) -> list[tuple[Wall, Wall]]:
    """Pairs of walls of ``a`` and ``b`` that are the same wall (``Wall.same_as``)."""
    return [(w, v) for w in a for v in b if w.same_as(v)]
