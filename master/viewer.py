"""meshcat view of the catheter (thesis Fig. 1.1): centerline and rigid tip, the free-space
shape as a ghost, the tissue surface, and a force arrow scaled and coloured by band.

The bending plane is meshcat's x-y plane (z toward the viewer), metres. The centerline is
drawn as a triangle-mesh tube (WebGL ignores line widths), one object per update so a
refresh is one message; :class:`CatheterViewer` throttles itself to ``rate_hz`` (≥ 20 Hz).
Scene geometry is pure (:func:`tube_mesh`, :func:`arc_points`) and tested without a browser.
"""
from __future__ import annotations

import math
import time

import numpy as np

from shared.units import GF

BAND_COLOURS = {"insufficient": 0xF2C200, "safe": 0x22AA22, "excessive": 0xDD2222, None: 0x888888}
CATHETER_COLOUR = 0x1A1A80
TIP_COLOUR = 0xB0B0B0
GHOST_COLOUR = 0x66AAFF
TISSUE_COLOUR = 0xD08080
ARROW_M_PER_N = 0.08
"""Force arrow length per newton (0.2 N ≈ 20 gf → 16 mm)."""


def tube_mesh(points: np.ndarray, radius: float, sides: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (M×3) and triangle faces (K×3 int) of a tube of ``radius`` (m) around a planar
    polyline ``points`` (N×2, m, z = 0)."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
        raise ValueError(f"points: need an N×2 polyline with N >= 2, got shape {p.shape}")
    tangent = np.gradient(p, axis=0)
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    tangent /= norm
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # in-plane normal
    ang = np.linspace(0.0, 2 * math.pi, sides, endpoint=False)
    c, s = np.cos(ang), np.sin(ang)
    # ring k of point i: p_i + r (cos a · n_i + sin a · z)
    xy = p[:, None, :] + radius * c[None, :, None] * normal[:, None, :]
    z = np.broadcast_to(radius * s[None, :], (len(p), sides))
    verts = np.concatenate([xy, z[..., None]], axis=2).reshape(-1, 3)
    faces = []
    for i in range(len(p) - 1):
        for k in range(sides):
            a, b = i * sides + k, i * sides + (k + 1) % sides
            faces.append((a, b, a + sides))
            faces.append((b, b + sides, a + sides))
    return verts, np.asarray(faces, dtype=np.uint32)


def arc_points(length: float, angle: float, n: int = 30) -> np.ndarray:
    """A constant-curvature arc from the base along +x that turns by ``angle`` (rad) over
    ``length`` (m): the ghost of the free-space shape for a given free tip angle."""
    s = np.linspace(0.0, length, n)
    if abs(angle) < 1e-9:
        return np.stack([s, np.zeros_like(s)], axis=1)
    k = angle / length
    return np.stack([np.sin(k * s) / k, (1 - np.cos(k * s)) / k], axis=1)


def _rotation_z(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def _translation(x: float, y: float, z: float = 0.0) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


class CatheterViewer:
    """A meshcat scene fed from ``slave/shape`` and ``slave/measured`` messages."""

    def __init__(self, vis=None, rate_hz: float = 25.0, diameter: float = 2.33e-3, flex_length: float = 0.065) -> None:
        import meshcat
        import meshcat.geometry as g
        if rate_hz < 20.0:
            raise ValueError(f"rate_hz: the view refreshes at >= 20 Hz, got {rate_hz}")
        self.g = g
        self.vis = vis if vis is not None else meshcat.Visualizer()
        self.period = 1.0 / rate_hz
        self.radius = diameter / 2
        self.flex_length = flex_length
        self._last = -math.inf
        self.updates = 0
        self.vis.delete()
        root = self.vis
        v = self.vis["catheter_scene"]
        self._v = v
        root["/Grid"].set_property("visible", False)
        root["/Axes"].set_property("visible", False)
        root["/Background"].set_property("top_color", [0.97, 0.97, 0.97])
        root["/Background"].set_property("bottom_color", [0.85, 0.85, 0.88])
        v["catheter/tip"].set_object(g.Cylinder(0.015, self.radius * 1.15),
                                     g.MeshLambertMaterial(color=TIP_COLOUR))
        v["tissue"].set_object(g.Box([0.12, 0.004, 0.03]),
                               g.MeshLambertMaterial(color=TISSUE_COLOUR, opacity=0.8, transparent=True))
        v["tissue"].set_property("visible", False)
        v["force/shaft"].set_object(g.Cylinder(1.0, 0.0008), g.MeshLambertMaterial(color=BAND_COLOURS[None]))
        v["force/head"].set_object(g.Cylinder(0.004, 0.0001, 0.0022), g.MeshLambertMaterial(color=BAND_COLOURS[None]))
        v["force"].set_property("visible", False)
        # the ~10 cm scene centred on the origin, the camera above the bending plane (+x right, +y up)
        v.set_transform(_translation(-0.045, -0.03, 0.0))
        root["/Cameras/default/rotated/<object>"].set_property("position", [0.0, 0.13, 0.0])

    def url(self) -> str:
        return self.vis.url()

    def close(self) -> None:
        """Stop the meshcat server this viewer started (if it started one)."""
        proc = getattr(getattr(self.vis, "window", None), "server_proc", None)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=5)

    def update(self, shape: dict | None, measured: dict | None, force: float | None = None,
               band: str | None = None, now: float | None = None, force_throttle: bool = False) -> bool:
        """Redraw from the newest messages; returns False when throttled."""
        now = time.monotonic() if now is None else now
        if not force_throttle and now - self._last < self.period - 1e-6:
            return False
        self._last = now
        g, v = self.g, self._v
        if shape and shape.get("points") and len(shape["points"]) >= 2:
            pts = np.asarray(shape["points"], dtype=float)
            verts, faces = tube_mesh(pts, self.radius)
            v["catheter/body"].set_object(g.TriangularMeshGeometry(verts, faces),
                                          g.MeshLambertMaterial(color=CATHETER_COLOUR))
            tip = (measured or {}).get("tip") or shape.get("tip")
            tip_len = float(shape.get("tip_length") or 0.015)
            if tip:
                x, y, phi = tip
                # the cylinder's axis is meshcat's y; turn it onto the tip direction, centred on the rigid link
                cx, cy = x - 0.5 * tip_len * math.cos(phi), y - 0.5 * tip_len * math.sin(phi)
                v["catheter/tip"].set_transform(_translation(cx, cy) @ _rotation_z(phi - math.pi / 2))
            free = shape.get("free_tip_angle") if shape.get("free_tip_angle") is not None else (measured or {}).get("free_tip_angle")
            if free is not None and math.isfinite(free):
                gverts, gfaces = tube_mesh(arc_points(self.flex_length, float(free)), self.radius * 0.8)
                v["ghost"].set_object(g.TriangularMeshGeometry(gverts, gfaces),
                                      g.MeshLambertMaterial(color=GHOST_COLOUR, opacity=0.35, transparent=True))
            tissue = shape.get("tissue")
            if tissue:
                (px, py), (nx, ny) = tissue["point"], tissue["normal"]
                off = float((measured or {}).get("tissue_position") or 0.0)
                theta = math.atan2(ny, nx) - math.pi / 2  # the box's thin side (y) along the normal
                v["tissue"].set_transform(_translation(px + nx * (off - 0.002), py + ny * (off - 0.002))
                                          @ _rotation_z(theta))
                v["tissue"].set_property("visible", True)
                self._normal = (nx, ny)
        f = force if force is not None else (measured or {}).get("force_measured") or (measured or {}).get("force_estimate")
        tip = (measured or {}).get("tip") or (shape or {}).get("tip")
        if f is not None and f > 0.2 * GF and tip:
            nx, ny = getattr(self, "_normal", (0.0, -1.0))
            length = max(f * ARROW_M_PER_N, 0.002)
            ang = math.atan2(-ny, -nx)  # the tissue pushes on the tip against its outward normal... drawn into the wall
            colour = BAND_COLOURS.get(band, BAND_COLOURS[None])
            x, y = tip[0], tip[1]
            shaft = _translation(x + 0.5 * length * math.cos(ang), y + 0.5 * length * math.sin(ang)) \
                @ _rotation_z(ang - math.pi / 2) @ np.diag([1.0, length, 1.0, 1.0])
            v["force/shaft"].set_object(g.Cylinder(1.0, 0.0008), g.MeshLambertMaterial(color=colour))
            v["force/shaft"].set_transform(shaft)
            v["force/head"].set_object(g.Cylinder(0.004, 0.0001, 0.0022), g.MeshLambertMaterial(color=colour))
            v["force/head"].set_transform(_translation(x + (length + 0.002) * math.cos(ang),
                                                       y + (length + 0.002) * math.sin(ang)) @ _rotation_z(ang - math.pi / 2))
            v["force"].set_property("visible", True)
        else:
            v["force"].set_property("visible", False)
        self.updates += 1
        return True
