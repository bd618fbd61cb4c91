"""Where to put curvature sensors on the tip (thesis §5.5.3, Fig. 5.18, eq 5.12).

Instead of the mean curvature over a window (eq 5.10), a sensor gives the curvature at one
point L from the base; its force index is κ_c(L)/κ_fs(L). For each candidate L the range
classifier of ``force_index`` is trained and tested, and the probability of estimating the
right range (the mean of the confusion matrix's diagonal) is reported against L.

For two sensing points L1, L2 the two indices are combined with a mixing weight α: the range
posteriors of the two points are mixed, P(k) = α·P(k | λ_L1) + (1 − α)·P(k | λ_L2), and the most
probable range is taken. (Eq 5.12 writes the mixture on the per-range correct rates; mixing
the posteriors sample by sample is what lets two points beat either one alone, as Fig. 5.18b
shows, so that is how it is applied here.)

Train and test: two-fold cross-validation (even/odd samples), so that every sample is
classified once by a model that did not see it.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from slave.vision.force_index import ForceRangeClassifier, confusion_matrix


@dataclass(frozen=True)
class ShapeSample:
    """Curvature profiles (1/mm at arc lengths s_mm) in contact and free at the same handle,
    and the true force range (0 insufficient, 1 safe, 2 excessive)."""

    s_mm: np.ndarray
    kappa_contact: np.ndarray
    s_free_mm: np.ndarray
    kappa_free: np.ndarray
    force_range: int


def point_index(sample: ShapeSample, at_mm: float, half_width_mm: float = 1.0) -> float:
    """κ_c(L)/κ_fs(L) of one sensing point (a sensor's ~2 mm gauge length averages its curvature)."""
    def mean_near(s, k):
        sel = np.abs(s - at_mm) <= half_width_mm
        if not np.any(sel):
            raise ValueError(f"at_mm {at_mm} mm lies outside the centerline (0-{s[-1]:.1f} mm)")
        return float(np.mean(k[sel]))
    kf = mean_near(sample.s_free_mm, sample.kappa_free)
    if abs(kf) < 1e-12:
        raise ValueError(f"free curvature at {at_mm} mm is zero")
    return mean_near(sample.s_mm, sample.kappa_contact) / kf


def folds(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The two (train, test) masks of the two-fold cross-validation: even and odd samples."""
    idx = np.arange(n)
    return [(idx % 2 == 0, idx % 2 == 1), (idx % 2 == 1, idx % 2 == 0)]


def cross_validated_posteriors(index: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """Posterior P(range | index) of every sample from the fold that did not train on it (N×3)."""
    x, r = np.asarray(index, dtype=float), np.asarray(ranges)
    post = np.zeros((len(r), 3))
    for train, test in folds(len(r)):
        clf = ForceRangeClassifier.fit(x[train], r[train])
        post[test] = clf.posterior(x[test])
    return post


def correct_rate(ranges: np.ndarray, estimated: np.ndarray) -> tuple[float, np.ndarray]:
    """(mean of the diagonal, diagonal) of the confusion matrix P(estimated | true)."""
    diag = np.diag(confusion_matrix(ranges, estimated))
    return float(np.nanmean(diag)), diag


def single_point_study(samples: Sequence[ShapeSample], points_mm: Sequence[float]) -> dict:
    """Correct-range rate against the position of one sensing point (Fig. 5.18a)."""
    ranges = np.array([s.force_range for s in samples])
    rates, diags = [], []
    for at in points_mm:
        lam = np.array([point_index(s, at) for s in samples])
        rate, diag = correct_rate(ranges, cross_validated_posteriors(lam, ranges).argmax(axis=1))
        rates.append(rate)
        diags.append(diag.tolist())
    best = int(np.argmax(rates))
    return {"points_mm": [float(p) for p in points_mm], "rate": rates, "diagonal": diags,
            "best_mm": float(points_mm[best]), "best_rate": rates[best]}


def two_point_study(samples: Sequence[ShapeSample], first_mm: float, second_mm: float,
                    alphas: Sequence[float] = tuple(np.linspace(0.0, 1.0, 21))) -> dict:
    """Correct-range rate against the mixing weight α of two sensing points (Fig. 5.18b)."""
    ranges = np.array([s.force_range for s in samples])
    p1 = cross_validated_posteriors(np.array([point_index(s, first_mm) for s in samples]), ranges)
    p2 = cross_validated_posteriors(np.array([point_index(s, second_mm) for s in samples]), ranges)
    rates = [correct_rate(ranges, (a * p1 + (1 - a) * p2).argmax(axis=1))[0] for a in alphas]
    best = int(np.argmax(rates))
    return {"points_mm": [float(first_mm), float(second_mm)], "alpha": [float(a) for a in alphas], "rate": rates,
            "best_alpha": float(alphas[best]), "best_rate": rates[best]}
