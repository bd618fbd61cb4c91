"""The simulated bench camera: geometry, sensor settings and frame latency.

A side camera looks straight at the bending plane (thesis ch. 5-6: Point Grey Dragonfly,
640×480, 30 fps). Pixel convention (docs/architecture.md): image columns run along +x, image *up* is +y;
``base_px`` is the pixel of the base point (sheath exit, frame origin) and ``mm_per_px`` the
scale. Pixel coordinates are OpenCV's: ``(u, v)`` = (column, row), the centre of pixel
``img[v, u]`` sits at integer ``(u, v)``, so a centroid from ``cv2.moments`` is directly
comparable with the truth. The mapping from the planar frame (m) to pixels is

    u = u0 + x / s,    v = v0 - y / s,    s = mm_per_px · 1e-3 m/px.

Parameters (:class:`CameraConfig`; defaults in brackets):

==========================  ==========  ========================================================
parameter                   default     meaning
==========================  ==========  ========================================================
``fps``                     30          frame rate, Hz (thesis §6.2)
``width``, ``height``       640, 480    image size, px (thesis §2.2, §6.2)
``mm_per_px``               0.2         scale; 128 × 96 mm field of view, 7 Fr tube ≈ 11.7 px
``base_px``                 (110, 400)  pixel (u, v) of the base point
``blur_sigma_px``           0.7         Gaussian optical blur (defocus + lens), px, applied
                                        analytically to every drawn edge; 0 = off
``read_noise_dn``           2.0         σ of additive read noise, DN (8-bit counts)
``electrons_per_dn``        40          conversion gain; shot-noise variance = signal / gain,
                                        DN² (≈ 2.2 DN σ on the 200 DN background)
``vignetting``              0.12        relative brightness loss at the image corners
``latency_frames``          (1, 2)      delivery delay, whole frames, drawn per frame
``marker_noise_px``         0.3         σ of centroid noise for the ground-truth tracker twin, px
``out_of_plane_deg``        0           tilt β of the catheter's bending plane out of the image
                                        plane, about the sheath axis (x), deg; 0 = off
==========================  ==========  ========================================================

With β ≠ 0 (a catheter that bends a little out of plane, a camera not quite square to it) the
camera sees the bending plane foreshortened across the sheath axis, orthographically:
:meth:`CameraConfig.project` maps a bending-plane point (x, y) to (x, y cos β) in the image
plane, and every frame and marker observation is of the projected points.
"""
from __future__ import annotations

import bisect
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, Generic, TypeVar

import numpy as np

T = TypeVar("T")


@dataclass(frozen=True)
class CameraConfig:
    """Camera geometry and sensor model; see the module docstring for the parameter table."""

    fps: float = 30.0
    width: int = 640
    height: int = 480
    mm_per_px: float = 0.2
    base_px: tuple[float, float] = (110.0, 400.0)
    blur_sigma_px: float = 0.7
    read_noise_dn: float = 2.0
    electrons_per_dn: float = 40.0
    vignetting: float = 0.12
    latency_frames: tuple[int, int] = (1, 2)
    marker_noise_px: float = 0.3
    out_of_plane_deg: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "base_px", tuple(float(c) for c in self.base_px))
        object.__setattr__(self, "latency_frames", tuple(int(c) for c in self.latency_frames))
        _positive("fps", self.fps)
        _positive("mm_per_px", self.mm_per_px)
        _positive("electrons_per_dn", self.electrons_per_dn)
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or not 16 <= value <= 8192:
                raise ValueError(f"{name} must be a whole number of pixels in 16..8192, got {value!r}")
        for name in ("blur_sigma_px", "read_noise_dn", "marker_noise_px"):
            _non_negative(name, getattr(self, name))
        if not (isinstance(self.out_of_plane_deg, (int, float)) and abs(self.out_of_plane_deg) < 60.0):
            raise ValueError(f"out_of_plane_deg must be a number of degrees in (-60, 60), got {self.out_of_plane_deg!r}")
        if not 0.0 <= self.vignetting < 1.0 or not np.isfinite(self.vignetting):
            raise ValueError(f"vignetting must be in [0, 1), got {self.vignetting!r}")
        if len(self.base_px) != 2 or not all(np.isfinite(self.base_px)):
            raise ValueError(f"base_px must be two finite pixel coordinates, got {self.base_px!r}")
        lo_hi = self.latency_frames
        if len(lo_hi) != 2 or lo_hi[0] < 0 or lo_hi[1] < lo_hi[0]:
            raise ValueError(f"latency_frames must be (min, max) whole frames with 0 <= min <= max, got {lo_hi!r}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "CameraConfig":
        """Build from a configuration section (e.g. the bench JSON's ``camera``); unknown keys
        are a ValueError naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown camera parameter(s): {', '.join(unknown)}")
        return cls(**dict(values))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (lists for the tuples)."""
        d = asdict(self)
        d["base_px"] = list(self.base_px)
        d["latency_frames"] = list(self.latency_frames)
        return d

    @property
    def metres_per_px(self) -> float:
        """Scale in m/px."""
        return self.mm_per_px * 1e-3

    @property
    def frame_period(self) -> float:
        """Time between exposures, s."""
        return 1.0 / self.fps

    @property
    def mean_latency(self) -> float:
        """Mean exposure-to-delivery delay, s: the middle of ``latency_frames`` in frame periods
        (what a datasheet would quote; a stream that cannot vary it per frame uses this)."""
        return 0.5 * (self.latency_frames[0] + self.latency_frames[1]) * self.frame_period

    def calibration(self) -> dict[str, Any]:
        """What a calibration of this camera yields: ``{"mm_per_px", "base_px"}``."""
        return {"mm_per_px": self.mm_per_px, "base_px": self.base_px}

    def project(self, points: np.ndarray) -> np.ndarray:
        """Bending-plane points (…×2, m) as the camera's image plane holds them (…×2, m):
        (x, y cos β), β = ``out_of_plane_deg`` (the points themselves when β = 0)."""
        if self.out_of_plane_deg == 0.0:
            return points
        p = np.array(points, dtype=float)
        p[..., 1] *= np.cos(np.radians(self.out_of_plane_deg))
        return p

    def project_normal(self, normal: np.ndarray) -> np.ndarray:
        """Unit normal, in the image plane, of the projection of a line with unit normal
        ``normal`` in the bending plane (see :meth:`project`)."""
        n = np.asarray(normal, dtype=float)
        if self.out_of_plane_deg == 0.0:
            return n
        m = np.array([n[0] * np.cos(np.radians(self.out_of_plane_deg)), n[1]])
        return m / np.linalg.norm(m)

    def to_px(self, points: np.ndarray) -> np.ndarray:
        """Planar-frame points (…×2, m) to pixel coordinates (…×2, u, v)."""
        p = np.asarray(points, dtype=float)
        s = self.metres_per_px
        return np.stack([self.base_px[0] + p[..., 0] / s, self.base_px[1] - p[..., 1] / s], axis=-1)

    def to_metres(self, pixels: np.ndarray) -> np.ndarray:
        """Pixel coordinates (…×2, u, v) to planar-frame points (…×2, m); inverse of :meth:`to_px`."""
        q = np.asarray(pixels, dtype=float)
        s = self.metres_per_px
        return np.stack([(q[..., 0] - self.base_px[0]) * s, (self.base_px[1] - q[..., 1]) * s], axis=-1)

    def exposures_between(self, t0: float, t1: float) -> np.ndarray:
        """Exposure times k/fps in the half-open interval (t0, t1], s."""
        k0 = int(np.floor(t0 * self.fps + 1e-9)) + 1
        k1 = int(np.floor(t1 * self.fps + 1e-9))
        return np.arange(k0, k1 + 1) / self.fps


class FrameDelay(Generic[T]):
    """Delivers camera frames (or what was computed from them) 1-2 frames after exposure.

    ``push(stamp, item)`` at each exposure; ``latest(now)`` returns the newest ``(stamp, item)``
    delivered by ``now``, or None before the first delivery. The delay of each frame is a whole
    number of frame periods drawn uniformly from ``latency_frames``; deliveries never overtake
    each other (a frame is never delivered before an older one), as on a real frame grabber.
    """

    def __init__(self, camera: CameraConfig, rng: np.random.Generator | None = None) -> None:
        self._camera = camera
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._due: list[float] = []          # delivery times, non-decreasing
        self._items: list[tuple[float, T]] = []
        self._last_due = -np.inf
        self._delivered: tuple[float, T] | None = None

    def push(self, stamp: float, item: T) -> float:
        """Queue the frame exposed at ``stamp`` (s); returns its delivery time (s)."""
        lo, hi = self._camera.latency_frames
        frames = int(self._rng.integers(lo, hi + 1))
        due = max(stamp + frames * self._camera.frame_period, self._last_due)
        self._last_due = due
        self._due.append(due)
        self._items.append((stamp, item))
        return due

    def latest(self, now: float) -> tuple[float, T] | None:
        """Newest frame delivered by ``now`` (s) as ``(exposure stamp, item)``, or None."""
        n = bisect.bisect_right(self._due, now + 1e-12)
        if n:
            self._delivered = self._items[n - 1]
            del self._due[:n]
            del self._items[:n]
        return self._delivered

    def pending(self) -> int:
        """Frames exposed but not yet delivered."""
        return len(self._items)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float, np.floating, np.integer)) and np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not (isinstance(value, (int, float, np.floating, np.integer)) and np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")


__all__ = ["CameraConfig", "FrameDelay"]
