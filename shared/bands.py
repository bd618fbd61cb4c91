"""Contact-force bands of thesis ch. 5 (docs/architecture.md): insufficient < 15 gf ≤ safe ≤ 35 gf < excessive.

One definition for the slave (the band it publishes), the master (gauge, feedback cues) and
the reports.
"""
from __future__ import annotations

import math

from shared.units import GF

INSUFFICIENT_GF = 15.0
"""Below this the contact is insufficient for a lesion, gf."""
EXCESSIVE_GF = 35.0
"""Above this the contact force is excessive (perforation risk), gf."""
INSUFFICIENT_BELOW = INSUFFICIENT_GF * GF
"""N."""
EXCESSIVE_ABOVE = EXCESSIVE_GF * GF
"""N."""
BANDS = ("insufficient", "safe", "excessive")


def force_band(force: float) -> str:
    """Band name for a contact-force magnitude in newtons."""
    if force < INSUFFICIENT_BELOW:
        return "insufficient"
    if force > EXCESSIVE_ABOVE:
        return "excessive"
    return "safe"


def band_of(force: float | None) -> str | None:
    """``force_band`` that tolerates a missing or non-finite force (None: no band)."""
    if force is None or not math.isfinite(force):
        return None
    return force_band(force)
