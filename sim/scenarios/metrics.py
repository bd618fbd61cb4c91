"""Scenario metrics (the metric keys of docs/commands.md): the one implementation lives in ``shared.metrics``
(the session reports of ``master.report`` use it too)."""
from shared.metrics import (BAND_GF, CONTACT_GF, KEYS, after_first_contact, clean, contact_loss_frac,  # noqa: F401
                            empty, estimate_rmse_gf, estimate_valid_frac, finite_or_none, force_control_metrics,
                            force_range_match, fti, fti_ratio,
                            in_band_frac, late_mean, overshoot_gf, resync_cycles, rms_error_gf, settling,
                            steady_state_error_gf)
