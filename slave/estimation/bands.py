"""Contact-force bands of thesis ch. 5 (DESIGN.md): insufficient < 15 gf ≤ safe ≤ 35 gf < excessive."""
from __future__ import annotations

from shared.units import GF

INSUFFICIENT_BELOW = 15.0 * GF
"""N."""
EXCESSIVE_ABOVE = 35.0 * GF
"""N."""


def force_band(force: float) -> str:
    """Band name for a contact-force magnitude in newtons."""
    if force < INSUFFICIENT_BELOW:
        return "insufficient"
    if force > EXCESSIVE_ABOVE:
        return "excessive"
    return "safe"
