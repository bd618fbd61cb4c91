"""Which way the tissue's friction leans the contact force: the tip's slide along the wall.

A tip pressed on tissue either sticks to it or slides. Sliding, the force on the tip leans
by atan μ off the wall normal against the slide (the edge of the Coulomb cone); sticking, it
stays inside the cone where the last slide left it. The state that says which is a play
operator on the tip's position p along the wall tangent (m):

    anchor ← clip(anchor, p − w, p + w),   s = (p − anchor)/w ∈ [−1, 1]

s = ±1 while the tip slides one way or the other, in between after it stopped and turned
back by less than 2w. The friction really turns over the stick range, the tissue's
tangential compliance times μ·F_n (0.11-0.15 mm at 15-20 gf on the bench tissue): w is that
(``stick_range``) where the camera resolves it, else ``play_sigmas`` standard deviations of
the filtered position, wide enough that noise does not flip a stuck tip's state and narrow
enough to follow a slide at once. With rendered frames through the slave's vision (~0.02 mm
per frame; the scenarios assume 0.04 mm) the stick range sets it; with the scenarios' fast
camera (0.12 mm assumed) the noise does.

The position is filtered by a constant-velocity Kalman filter (filterpy: F, H, Q, R), whose
velocity state follows a slide without the lag a running average adds at heart rates.
Pure state, stepped per camera frame: ``update(stamp, p)``.
"""
from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter


class WallSlide:
    """Friction state s ∈ [−1, 1] from the tip's position along the wall (module docstring).

    ``position_sigma``: camera noise of that position (m); ``accel_sigma``: white-noise
    acceleration of the tip along the wall in the filter's model (m/s²); ``play_sigmas``: the
    play's half-width in standard deviations of the filtered position; ``stick_range``: its
    least half-width (m)."""

    def __init__(self, position_sigma: float, accel_sigma: float, play_sigmas: float,
                 stick_range: float = 0.0) -> None:
        for name, v in (("position_sigma", position_sigma), ("accel_sigma", accel_sigma),
                        ("play_sigmas", play_sigmas)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if not (math.isfinite(stick_range) and stick_range >= 0):
            raise ValueError(f"stick_range must be finite and >= 0, got {stick_range!r}")
        self.position_sigma = float(position_sigma)
        self.accel_sigma = float(accel_sigma)
        self.play_sigmas = float(play_sigmas)
        self.stick_range = float(stick_range)
        self.reset()

    def reset(self) -> None:
        """Forget the track (the next position starts it afresh, the tip taken as sticking)."""
        self._kf: KalmanFilter | None = None
        self._stamp: float | None = None
        self._anchor: float | None = None

    def center(self) -> None:
        """Put the state at the cone's centre (s = 0) where the tip is now: no friction yet
        (off contact, so that a new contact starts from the wall normal)."""
        if self._kf is not None:
            self._anchor = float(self._kf.x[0])

    def update(self, stamp: float, p: float) -> float:
        """Take the tip's position ``p`` (m) along the wall at ``stamp`` (s); returns s."""
        if not (math.isfinite(stamp) and math.isfinite(p)):
            raise ValueError(f"stamp and p must be finite, got {stamp!r}, {p!r}")
        if self._kf is None:
            kf = KalmanFilter(dim_x=2, dim_z=1)
            kf.x = np.array([p, 0.0])
            kf.P = np.diag([self.position_sigma ** 2, (self.accel_sigma * 1.0) ** 2])  # velocity: a second's worth
            kf.H = np.array([[1.0, 0.0]])
            kf.R = np.array([[self.position_sigma ** 2]])
            self._kf = kf
        else:
            dt = stamp - self._stamp
            if dt > 0:
                self._kf.F = np.array([[1.0, dt], [0.0, 1.0]])
                self._kf.Q = Q_discrete_white_noise(2, dt, self.accel_sigma ** 2)
                self._kf.predict()
            self._kf.update(np.array([p]))
        self._stamp = stamp if self._stamp is None else max(stamp, self._stamp)
        x, w = float(self._kf.x[0]), play_half_width(self.stick_range, self.play_sigmas, float(self._kf.P[0, 0]))
        self._anchor = x if self._anchor is None else min(max(self._anchor, x - w), x + w)
        return (x - self._anchor) / w


def play_half_width(stick_range: float, play_sigmas: float, variance: float) -> float:
    """The play's half-width (m): the stick range ``stick_range`` (m), or ``play_sigmas``
    standard deviations of the filtered position (``variance``, m²) where that is wider."""
    return max(stick_range, play_sigmas * math.sqrt(variance))


__all__ = ["WallSlide", "play_half_width"]
