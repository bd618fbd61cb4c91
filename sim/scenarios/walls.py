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
"""Each scenario's default wall (its ``wall_y_mm`` and ``tissue.tilt_deg`` settings)."""

HELD_OUT_WALLS: tuple[Wall, ...] = (Wall(24.0, 0.0), Wall(27.5, 8.0), Wall(29.0, -7.0))
"""The three further walls the out-of-sample static-wall check runs on."""


def rotate(v, angle: float) -> np.ndarray:
    """``v`` (2,) turned by ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def overlapping(a: tuple[Wall, ...], b: tuple[Wall, ...]) -> list[tuple[Wall, Wall]]:
    """Pairs of walls of ``a`` and ``b`` that are the same wall (``Wall.same_as``)."""
    return [(w, v) for w in a for v in b if w.same_as(v)]
