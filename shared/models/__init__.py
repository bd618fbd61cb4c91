"""Pure catheter models (numpy/scipy, SI units, frame of docs/architecture.md).

* ``beam`` — exact large-deflection cantilever (§2.3.1-2.3.2): forward shape, inverse force.
* ``fem`` — co-rotational 2D frame FEM with load increments (§2.3.4).
* ``prb3r`` — PRB 3R model (§3.2): kinematics, statics, sensorless force estimate, full-pose
  least squares, and the §3.4 parameter search ``optimize``.
* ``kinematics`` — constant-curvature arc and the D-H model of Table 5.1 (§5.3).
* ``maps`` — fitted handle → angle (eq 3.12, push/pull) and strain-sensor maps (eqs 4.1, 4.2).
"""
