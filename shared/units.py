"""Unit conversions. Everything inside the code is SI; names carry any other unit."""

GF = 9.80665e-3
"""One gram-force in newtons."""

MM = 1e-3
"""One millimetre in metres."""


def gf_to_n(force_gf: float) -> float:
    """Gram-force to newtons."""
    return force_gf * GF


def n_to_gf(force_n: float) -> float:
    """Newtons to gram-force."""
    return force_n / GF
