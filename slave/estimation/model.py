"""The calibrated catheter model as the slave uses it.

One adapter over a calibration (PRB 3R model + handle-to-angle hysteresis map + the
identified handle→tip response), so estimators and controllers ask the same questions in
the same units (m, rad, N, N·m, s):

* ``free_angle(handle, direction)`` — free-space tip angle on the push (+1) / pull (-1)
  branch (eq 3.12 form, fitted); ``free_angle_play(handle, phi_prev)`` follows the play
  operator between the branches;
* ``handle_for_angle(angle, direction)`` — the inverse map, clamped to the handle range;
* ``free_configuration(phi_free, handle, rate)`` — PRB rest angles of the free shape with tip
  angle phi_free: the calibration's measured free configuration where it has one (push
  branch, blended toward the pull branch's as the play state at ``handle`` moves from the
  push to the pull branch), else the tip-moment distribution; shifted by the wire's viscous
  drag in proportion to the free angle's rate (``prb.drag``) when the calibration has it;
* ``force(phi, phi_free, direction, handle, rate)`` — the sensorless force of ch. 3/4/6
  (signed: < 0 when the observed angle would need a pull), times the calibration's
  ``force_gain``;
* ``free_tip(phi_free)`` — free-space tip pose, and ``angle_for_normal_shift`` — the free
  angle that moves the free tip by a given distance along a direction (motion compensation);
* ``measured_free_position(phi_free, direction)`` — where the camera saw the free tip along a
  direction at that angle (the calibration's free-tip table), for contact detection;
* ``wall_friction`` — the tip-tissue friction coefficient of the calibration.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from slave.estimation.response import HandleResponse


class CatheterModel:
    """Calibrated PRB 3R + hysteresis map + handle response, all from one calibration
    (``shared.calibration.Calibration``)."""

    def __init__(self, calibration: Any) -> None:
        # shared.calibration.Calibration: ``model`` is the PRB3R, ``prb`` its parameters
        prb = getattr(calibration, "model", None)
        if not hasattr(prb, "force_from_angle"):
            prb = getattr(calibration, "prb", None)
        hmap = getattr(calibration, "handle_map", None)
        if not hasattr(prb, "force_from_angle") or hmap is None:
            raise ValueError("calibration: needs a PRB model and a handle map ('handle_map')")
        self.calibration = calibration
        self.prb = prb
        rest = getattr(calibration, "rest_angles", None)
        if callable(rest):
            self._rest = {1: lambda phi: rest(phi, "push"), -1: lambda phi: rest(phi, "pull")}
        else:
            self._rest = {1: prb.moment_rest_angles, -1: prb.moment_rest_angles}
        self.hmap = hmap
        self.has_branches = hasattr(hmap, "push") and hasattr(hmap, "pull")
        resp = getattr(calibration, "response", None)
        # no response in the file (version 1): the tip follows the map at once
        self.response = HandleResponse() if resp is None else HandleResponse.from_dict(resp.to_dict())
        self.force_gain = float(getattr(calibration, "force_gain", 1.0))
        """Factor on the PRB's force fitted against the force sensor on the sliding presses."""
        drag = getattr(getattr(calibration, "prb", None), "drag", None)
        self.drag = None if drag is None else np.asarray(drag, dtype=float)
        """Rest-angle shift per unit of the free angle's rate (3,), s (``PRBParams.drag``), or None."""
        self.wall_friction = float(getattr(calibration, "wall_friction", None) or 0.0)
        """Coulomb coefficient μ of the tip on the tissue (0 when the calibration has none)."""
        tcm = getattr(calibration, "tip_compliance", None)
        self.slip_compliance = float(getattr(tcm, "slip_m_per_n", 0.0) or 0.0)
        """Axial slip of the body in the sheath per newton of tip force along x, m/N
        (``tip_compliance.slip_m_per_n``; 0 when the calibration has none)."""
        self.free_tip_table = getattr(calibration, "free_tip", None)
        """Measured push-branch free tip position against angle (``FreeTipTable``), or None."""
        rng = getattr(hmap, "handle_range", (0.0, 0.021))
        self.handle_range = (float(rng[0]), float(rng[1]))
        self._normal_tables: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._normal_runs: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    # -- handle map ----------------------------------------------------------------------
    def free_angle(self, handle: float, direction: int = 0) -> float:
        """Free-space tip angle (rad) at handle ``handle`` (m) on the branch of ``direction``
        (+1 push, -1 pull, 0 = midway between the branches)."""
        if not self.has_branches:
            return float(self.hmap.angle(handle))
        if direction == 0:
            return 0.5 * (float(self.hmap.angle(handle, 1)) + float(self.hmap.angle(handle, -1)))
        return float(self.hmap.angle(handle, 1 if direction > 0 else -1))

    def free_angle_play(self, handle: float, phi_prev: float | None) -> float:
        """Free-space angle (rad) after moving to ``handle`` (m) from angle ``phi_prev``:
        the play operator between the push and pull branches."""
        if phi_prev is None or not math.isfinite(phi_prev):
            return self.free_angle(handle, 0)
        if not self.has_branches:
            return float(self.hmap.angle(handle))
        return float(self.hmap.step(handle, phi_prev))

    def handle_for_angle(self, angle: float, direction: int = 0) -> float:
        """Handle (m) whose free-space angle is ``angle`` (rad), clamped to the map's range."""
        if not self.has_branches:
            return float(self.hmap.inverse(angle, clip=True))
        if direction == 0:
            return 0.5 * (float(self.hmap.inverse(angle, 1, clip=True))
                          + float(self.hmap.inverse(angle, -1, clip=True)))
        return float(self.hmap.inverse(angle, 1 if direction > 0 else -1, clip=True))

    @property
    def angle_range(self) -> tuple[float, float]:
        lo, hi = self.handle_range
        a = [self.free_angle(lo, s) for s in (1, -1)] + [self.free_angle(hi, s) for s in (1, -1)]
        return min(a), max(a)

    # -- PRB -----------------------------------------------------------------------------
    def free_configuration(self, phi_free, handle: float | None = None, rate: float = 0.0):
        """PRB rest angles (..., 3) in rad of the unloaded tip bent to ``phi_free`` (rad): the
        push branch's free configuration, or with ``handle`` (m) the push and pull branches'
        weighted by where ``phi_free`` lies between the two branches' angles at that handle
        (the play state: 0 on the push branch, 1 on the pull branch); plus ``rate``·drag, the
        wire's viscous drag at the free angle's rate ``rate`` (rad/s; none without
        ``prb.drag``)."""
        rest = self._settled_configuration(phi_free, handle)
        if self.drag is None or rate == 0.0:
            return rest
        return rest + float(rate) * self.drag

    def _settled_configuration(self, phi_free, handle: float | None) -> np.ndarray:
        """``free_configuration`` without the drag: the sweep's settled shapes."""
        push = np.asarray(self._rest[1](phi_free), dtype=float)
        if handle is None or not self.has_branches:
            return push
        on_push, on_pull = self.free_angle(handle, 1), self.free_angle(handle, -1)
        if abs(on_pull - on_push) < 1e-9:
            return push
        w = min(max((float(phi_free) - on_push) / (on_pull - on_push), 0.0), 1.0)
        return push if w == 0.0 else (1.0 - w) * push + w * np.asarray(self._rest[-1](phi_free), dtype=float)

    def force(self, phi: float, phi_free: float, direction: float, handle: float | None = None,
              rate: float = 0.0) -> float:
        """Signed |F| (N) along ``direction`` (rad) turning the tip bent to ``phi_free`` into
        ``phi``; NaN when no stable equilibrium explains the angle. With ``handle`` (m) the
        free configuration follows the play state between the knob branches; ``rate``
        (rad/s): the free angle's rate, for the wire drag's shift of that configuration."""
        return self.force_gain * self.prb_force(phi, phi_free, direction, handle, rate)

    def prb_force(self, phi: float, phi_free: float, direction: float, handle: float | None = None,
                  rate: float = 0.0) -> float:
        """``force`` before the calibration's ``force_gain`` (N): the PRB's own figure."""
        rest = self.free_configuration(phi_free, handle, rate)
        return float(self.prb.force_from_angle(phi, 0.0, direction, errors="nan", rest=rest))

    def free_tip(self, phi_free: float) -> np.ndarray:
        """Free-space tip pose [x (m), y (m), phi (rad)] for free angle ``phi_free`` (rad)."""
        return np.asarray(self.prb.pose(self.free_configuration(phi_free)), dtype=float)

    def measured_free_position(self, phi_free: float, direction: float) -> float | None:
        """Free tip position (m) along ``direction`` (rad) at free angle ``phi_free`` (rad) as the
        calibration's sweep measured it, or None without a free-tip table."""
        if self.free_tip_table is None:
            return None
        return float(self.free_tip_table.along(phi_free, direction))

    def _normal_table(self, axis_angle: float) -> tuple[np.ndarray, np.ndarray]:
        key = round(axis_angle, 6)
        if key not in self._normal_tables:
            lo, hi = self.angle_range
            phis = np.linspace(lo - 0.2, hi + 0.2, 241)
            poses = np.asarray(self.prb.pose(self.free_configuration(phis)))
            n = np.array([math.cos(axis_angle), math.sin(axis_angle)])
            self._normal_tables[key] = (phis, poses[:, :2] @ n)
        return self._normal_tables[key]

    def normal_position(self, phi_free: float, axis_angle: float) -> float:
        """Free tip position (m) along the unit vector at ``axis_angle`` (rad)."""
        phis, pn = self._normal_table(axis_angle)
        return float(np.interp(phi_free, phis, pn))

    def _monotonic_runs(self, axis_angle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each index i ≥ 1 of the normal table: the sign of its segment (i−1, i) and the
        table indices [lo, hi] of the run of segments around it with that sign of slope (found
        once per table, in one pass, not on every call)."""
        key = round(axis_angle, 6)
        if key not in self._normal_runs:
            _, pn = self._normal_table(axis_angle)
            d = np.sign(np.diff(pn))  # segment j joins table points j and j + 1
            first = np.r_[True, d[1:] != d[:-1]]
            run = np.cumsum(first) - 1  # each segment's run
            starts = np.flatnonzero(first)
            ends = np.r_[starts[1:] - 1, len(d) - 1]  # each run's last segment
            self._normal_runs[key] = (np.r_[0.0, d], np.r_[0, starts[run]], np.r_[0, ends[run] + 1])
        return self._normal_runs[key]

    def prepare_normal_tables(self, axis_angle: float) -> None:
        """Build the tables ``angle_for_normal_shift`` reads along ``axis_angle`` now (they are
        otherwise built on first use: on the control thread, a tick's work)."""
        self._monotonic_runs(axis_angle)

    def angle_for_normal_shift(self, phi_free: float, shift: float, axis_angle: float) -> float:
        """Free angle (rad) that moves the free tip from its pose at ``phi_free`` by ``shift``
        (m) along ``axis_angle`` (rad), on the monotonic stretch around ``phi_free``."""
        phis, pn = self._normal_table(axis_angle)
        slopes, los, his = self._monotonic_runs(axis_angle)
        i = min(max(int(np.searchsorted(phis, phi_free)), 1), len(phis) - 1)
        slope = slopes[i]
        if slope == 0:
            return phi_free
        lo, hi = los[i], his[i]
        seg_p, seg_n = phis[lo:hi + 1], pn[lo:hi + 1]
        target = float(np.interp(phi_free, phis, pn)) + shift
        if slope < 0:
            seg_p, seg_n = seg_p[::-1], seg_n[::-1]
        return float(np.interp(target, seg_n, seg_p))


def finite(*values: float | None) -> bool:
    """True when every value is a finite number."""
    return all(v is not None and math.isfinite(v) for v in values)
