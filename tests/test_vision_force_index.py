"""Force index (eq 5.10), per-range Gaussian classes, confusion matrices and sensor placement."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from shared.calibration import ForceIndexModel
from slave.vision.force_index import (TABLE_5_3, ForceRangeClassifier, confusion_matrix, force_index, force_range,
                                      format_confusion, window_mean_curvature)
from slave.vision.placement import ShapeSample, point_index, single_point_study, two_point_study


def test_force_ranges_follow_the_thesis_bounds():
    np.testing.assert_array_equal(force_range([0.0, 14.99, 15.0, 35.0, 35.01, 80.0]), [0, 0, 1, 1, 2, 2])
    with pytest.raises(ValueError):
        force_range([-1.0])


def test_window_mean_and_index():
    s = np.arange(0.0, 80.0, 0.5)
    k = np.where((s >= 35) & (s <= 50), 0.02, 0.5)
    assert window_mean_curvature(s, k) == pytest.approx(0.02)
    assert force_index(0.03, 0.02) == pytest.approx(1.5)
    with pytest.raises(ValueError, match="window"):
        window_mean_curvature(s[:40], k[:40])
    with pytest.raises(ValueError, match="free-space"):
        force_index(0.03, 0.0)


def test_equal_prior_gaussians_reach_the_bayes_rate():
    # three unit-variance classes 3σ apart: the decision boundaries sit half way, so each
    # class is right with probability Φ(1.5) (outer classes: one-sided, middle: two-sided)
    rng = np.random.default_rng(0)
    n = 4000
    ranges = np.repeat([0, 1, 2], n)
    lam = np.concatenate([rng.normal(m, 1.0, n) for m in (0.0, 3.0, 6.0)])
    clf = ForceRangeClassifier.fit(lam, ranges)
    np.testing.assert_allclose(clf.means, [0, 3, 6], atol=0.08)
    P = confusion_matrix(ranges, clf.predict(lam))
    assert P[0, 0] == pytest.approx(norm.cdf(1.5), abs=0.02)
    assert P[1, 1] == pytest.approx(2 * norm.cdf(1.5) - 1, abs=0.02)
    assert P[0, 2] == 0.0 and np.allclose(P.sum(axis=1), 1.0)
    exact = ForceRangeClassifier(clf.labels, np.array([0.0, 3.0, 6.0]), np.ones(3))
    post = exact.posterior(np.array([1.5]))
    assert post[0, 0] == pytest.approx(post[0, 1], rel=1e-9) and post.sum() == pytest.approx(1.0)


def test_classifier_round_trips_through_the_calibration_model():
    clf = ForceRangeClassifier.fit(np.array([1.0, 1.02, 1.1, 1.12, 1.3, 1.35]), np.array([0, 0, 1, 1, 2, 2]))
    model = clf.to_model()
    assert isinstance(model, ForceIndexModel)
    again = ForceRangeClassifier.from_model(ForceIndexModel.from_dict(model.to_dict(), "force_index"))
    np.testing.assert_array_equal(again.predict([1.01, 1.11, 1.33]), [0, 1, 2])


def test_confusion_table_prints_beside_the_thesis():
    text = format_confusion(np.eye(3), np.array(TABLE_5_3), "sim", "thesis Table 5.3")
    assert "thesis Table 5.3" in text and "0.96" in text and text.count("\n") == 4


def _shape_samples(rng, n=240):
    """Curvature profiles where contact changes the curvature only beyond 40 mm, in proportion to force."""
    s = np.arange(0.0, 80.0, 0.5)
    out = []
    for _ in range(n):
        f = rng.uniform(0, 60)
        free = 0.02 + rng.normal(0, 2e-4, s.size)
        gain = np.where(s > 40, 0.004, 0.0)
        contact = 0.02 * (1 + gain * f) + rng.normal(0, 2e-4, s.size)
        out.append(ShapeSample(s, contact, s, free, int(force_range(f))))
    return out


def test_single_point_study_finds_the_informative_section():
    res = single_point_study(_shape_samples(np.random.default_rng(1)), np.arange(20.0, 60.1, 5.0))
    assert res["best_mm"] > 40.0
    assert res["best_rate"] > 0.85
    assert max(r for p, r in zip(res["points_mm"], res["rate"]) if p < 40) < 0.6   # no information there


def test_two_point_mixing_weight_prefers_the_informative_point():
    res = two_point_study(_shape_samples(np.random.default_rng(2)), 30.0, 50.0)
    assert res["best_alpha"] < 0.5                     # weight (1 - α) goes to the 50-mm point
    assert res["rate"][0] > res["rate"][-1] + 0.2      # α = 0: 50 mm only; α = 1: 30 mm only


def test_point_index_outside_the_curve_is_refused():
    s = np.arange(0.0, 40.0, 0.5)
    with pytest.raises(ValueError, match="at_mm"):
        point_index(ShapeSample(s, np.ones_like(s), s, np.ones_like(s), 0), 60.0)


def test_force_index_on_simulated_contact_grows_with_force():
    cs = pytest.importorskip("sim.calibration_session")
    from dataclasses import replace
    plan = replace(cs.EXPERIMENT_PLAN, loaded_handles_mm=(15.0, 19.5), samples_per_handle=8)
    samples = cs.force_index_samples(plan=plan, seed=4, frames=1)
    lam = np.array([window_mean_curvature(s["s_mm"], s["kappa_per_mm"])
                    / window_mean_curvature(s["free_s_mm"], s["free_kappa_per_mm"]) for s in samples])
    force = np.array([np.hypot(*s["force"]) for s in samples])
    assert np.corrcoef(lam, force)[0, 1] > 0.7         # Fig. 5.15: the index rises with the contact force
