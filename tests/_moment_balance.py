"""The rod's moment balance, written from a recorded state (not the rod's own residual): an
independent check of the simulated bench's ground truth, shared by the tests and
``bench/moment_balance.py``.

At every joint j the bending moment EI·(Δθ_j − α_j)/cell_j equals the moment of the tip loads
about it: the contact force at the distal end P and, for side contact, the force on the rigid
tip's proximal end Q, M_j = (P − X_j) × F_P + (Q − X_j) × F_Q. At the base the body's rotation
spring carries the whole moment: k_rot·θ_0 = M_0.
"""
from __future__ import annotations

import numpy as np


def moment_imbalance(truth, catheter) -> float:
    """max over the joints and the base spring of |bending − load moment|, over the largest
    load moment (dimensionless). ``truth``: ``sim.world.Truth``; ``catheter``: its config."""
    pts = truth.centerline                                  # base, segment ends, distal end of the rigid tip
    seg = np.diff(pts, axis=0)
    theta = np.concatenate([[truth.base_rotation], np.arctan2(seg[:, 1], seg[:, 0])])
    n = catheter.segments
    h = catheter.flex_length / n
    cell = np.full(n + 1, h)
    cell[0] = cell[-1] = h / 2
    m_bend = catheter.ei / cell * (np.diff(theta) - truth.rest_angles)
    fs = np.array(truth.side_force)
    fp = np.array(truth.contact_force) - fs
    rp, rq = pts[-1] - pts[:n + 1], pts[-2] - pts[:n + 1]  # joint j sits at node j
    m = rp[:, 0] * fp[1] - rp[:, 1] * fp[0] + rq[:, 0] * fs[1] - rq[:, 1] * fs[0]
    base = catheter.base_rot_stiffness * truth.base_rotation - m[0]
    return max(float(np.max(np.abs(m_bend - m))), abs(base)) / max(float(np.max(np.abs(m))), 1e-9)
