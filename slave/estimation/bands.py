"""Contact-force bands of thesis ch. 5: the one definition lives in ``shared.bands``."""
from shared.bands import EXCESSIVE_ABOVE, INSUFFICIENT_BELOW, band_of, band_posteriors, force_band  # noqa: F401
