"""The force-range agreement metric (``shared.metrics.force_range_match``) on hand-made records."""
import numpy as np
import pytest

from shared import metrics as M
from shared.units import GF


def test_force_range_match_scores_each_true_range_and_counts_invalid_estimates_as_misses():
    t = np.arange(10.0)
    truth = np.array([0.0, 10, 10, 10, 10, 20, 20, 20, 40, 40]) * GF  # free, 4 insufficient, 3 safe, 2 excessive
    est = np.array([0.0, 10, 16, np.nan, 12, 20, 14, 30, 36, 34]) * GF
    out = M.force_range_match(t, truth, est, t)
    assert out["insufficient"] == pytest.approx(2 / 4)  # 16 gf is safe, the NaN is a miss
    assert out["safe"] == pytest.approx(2 / 3)
    assert out["excessive"] == pytest.approx(1 / 2)


def test_force_range_match_reads_the_truth_at_the_frame_time_and_skips_ranges_not_reached():
    t = np.array([0.0, 1.0, 2.0])
    truth = np.array([10.0, 10.0, 30.0]) * GF
    est = np.array([10.0, 10.0]) * GF
    stamps = np.array([0.5, 1.5])  # the second frame saw 20 gf: safe
    out = M.force_range_match(t, truth, est, stamps)
    assert out == {"insufficient": 1.0, "safe": 0.0, "excessive": None}
