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


def band_posteriors(force: float, sigma: float) -> dict[str, float]:
    """P(band | estimate) for a force estimate ``force`` (N) with standard deviation ``sigma``
    (N): the true force's likelihood is Gaussian about the estimate and the prior flat (equal
    priors, as eq 5.11), so each band's posterior is the Gaussian's mass over it (forces
    below 0 count as insufficient). ``sigma`` <= 0 puts all mass on the estimate's band."""
    if not (math.isfinite(force) and math.isfinite(sigma)):
        raise ValueError(f"force and sigma must be finite, got {force!r}, {sigma!r}")
    if sigma <= 0:
        return {b: float(b == force_band(force)) for b in BANDS}

    def cdf(x: float) -> float:
        return 0.5 * (1.0 + math.erf((x - force) / (sigma * math.sqrt(2.0))))
    lo, hi = cdf(INSUFFICIENT_BELOW), cdf(EXCESSIVE_ABOVE)
    return {"insufficient": lo, "safe": hi - lo, "excessive": 1.0 - hi}


def band_of(force: float | None) -> str | None:
    """``force_band`` that tolerates a missing or non-finite force (None: no band)."""
    if force is None or not math.isfinite(force):
        return None
    return force_band(force)
