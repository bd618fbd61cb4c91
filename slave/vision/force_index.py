"""Force range from the shape of the tip: force index and Gaussian classes (thesis §5.4).

The force index (eq 5.10) compares the mean curvature of a window of the flexing section
(3.5-5 cm from the base point, where contact changes the shape most) in contact with the mean
free-space curvature of the same window at the same handle displacement:

    λ_F = E{κ_c(L, d)}|L∈window / E{κ_fs(L, d)}|L∈window

Each force range — insufficient (< 15 gf), safe (15-35 gf), excessive (> 35 gf) — is
modelled by a Gaussian of λ_F; with equal priors (ω_k = 1/3, eq 5.11) the most probable range
wins. The same classifier takes a vector index (one λ per sensing point, ``placement``),
then with independent (diagonal) Gaussians per range.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shared.units import GF

LABELS = ("insufficient", "safe", "excessive")
SHORT = {"insufficient": "I", "safe": "S", "excessive": "E"}
BOUNDS_GF = (15.0, 35.0)
"""Range limits (gf): insufficient < 15 ≤ safe ≤ 35 < excessive (thesis §5.4.1)."""
WINDOW_MM = (35.0, 50.0)
"""Arc-length window (mm from the base point) of eq 5.10."""
TABLE_5_3 = ((0.96, 0.04, 0.0), (0.11, 0.89, 0.0), (0.0, 0.13, 0.87))
"""Thesis Table 5.3 (first catheter), rows the true range I, S, E, columns the estimate."""
TABLE_5_4 = ((0.94, 0.06, 0.0), (0.05, 0.92, 0.03), (0.0, 0.19, 0.81))
"""Thesis Table 5.4 (second catheter), same layout."""


def force_range(force_gf: float | np.ndarray) -> np.ndarray:
    """Range index per force magnitude (gf): 0 insufficient, 1 safe, 2 excessive."""
    f = np.asarray(force_gf, dtype=float)
    if np.any(~np.isfinite(f)) or np.any(f < 0):
        raise ValueError("force_gf must be finite and >= 0")
    return np.where(f < BOUNDS_GF[0], 0, np.where(f <= BOUNDS_GF[1], 1, 2))


def force_range_of_newtons(force_n: float | np.ndarray) -> np.ndarray:
    """``force_range`` for magnitudes in N."""
    return force_range(np.asarray(force_n, dtype=float) / GF)


def window_mean_curvature(s_mm: np.ndarray, curvature_per_mm: np.ndarray,
                          window_mm: tuple[float, float] = WINDOW_MM) -> float:
    """Mean curvature (1/mm) over the samples with arc length in ``window_mm`` (eq 5.10's E{κ})."""
    s = np.asarray(s_mm, dtype=float)
    k = np.asarray(curvature_per_mm, dtype=float)
    lo, hi = window_mm
    if not lo < hi:
        raise ValueError(f"window_mm must be (low, high) with low < high, got {window_mm!r}")
    if s.shape != k.shape or s.ndim != 1:
        raise ValueError("s_mm and curvature_per_mm must be 1-D arrays of one length")
    sel = (s >= lo) & (s <= hi)
    if np.count_nonzero(sel) < 2:
        raise ValueError(f"the centerline ({s[-1] if s.size else 0:.1f} mm) does not cover the window {window_mm} mm")
    return float(np.mean(k[sel]))


def force_index(kappa_contact_mean: float | np.ndarray, kappa_free_mean: float | np.ndarray) -> np.ndarray:
    """λ_F (eq 5.10): contact over free-space mean curvature of the same window and handle."""
    kc = np.asarray(kappa_contact_mean, dtype=float)
    kf = np.asarray(kappa_free_mean, dtype=float)
    if np.any(np.abs(kf) < 1e-12):
        raise ValueError("free-space curvature is zero: the force index needs a bent tip")
    return kc / kf


@dataclass(frozen=True)
class ForceRangeClassifier:
    """One Gaussian per range (means, stds: shape (3,) or (3, m) for m sensing points), equal priors."""

    labels: tuple[str, ...]
    means: np.ndarray
    stds: np.ndarray

    @classmethod
    def fit(cls, index: np.ndarray, ranges: np.ndarray, labels: Sequence[str] = LABELS,
            min_std: float = 1e-3) -> "ForceRangeClassifier":
        """Gaussian per range from training indices (N or N×m) and their range indices (N)."""
        x = np.asarray(index, dtype=float)
        r = np.asarray(ranges)
        if x.ndim == 1:
            x = x[:, None]
        if x.ndim != 2 or r.shape != (x.shape[0],):
            raise ValueError("index must be N or N×m and ranges N")
        if np.any(~np.isfinite(x)):
            raise ValueError("index must be finite")
        means, stds = [], []
        for k in range(len(labels)):
            xs = x[r == k]
            if len(xs) < 2:
                raise ValueError(f"need at least 2 training samples of range {labels[k]!r}, got {len(xs)}")
            means.append(xs.mean(axis=0))
            stds.append(np.maximum(xs.std(axis=0, ddof=1), min_std))
        squeeze = np.asarray(index).ndim == 1
        m, s = np.array(means), np.array(stds)
        return cls(tuple(labels), m[:, 0] if squeeze else m, s[:, 0] if squeeze else s)

    def log_likelihood(self, index: np.ndarray) -> np.ndarray:
        """log N(λ; μ_k, σ_k) per sample and range (N×3), summed over sensing points."""
        x = np.asarray(index, dtype=float)
        mu, sd = np.asarray(self.means, dtype=float), np.asarray(self.stds, dtype=float)
        if mu.ndim == 1:
            x = x.reshape(-1, 1)
            mu, sd = mu[:, None], sd[:, None]
        else:
            x = x.reshape(-1, mu.shape[1])
        z = (x[:, None, :] - mu[None]) / sd[None]
        return np.sum(-0.5 * z * z - np.log(sd[None] * np.sqrt(2 * np.pi)), axis=-1)

    def posterior(self, index: np.ndarray) -> np.ndarray:
        """P(range | λ) per sample (N×3): Gaussian likelihoods with equal priors (eq 5.11, ω_k = 1/3)."""
        ll = self.log_likelihood(index)
        ll -= ll.max(axis=1, keepdims=True)
        p = np.exp(ll)
        return p / p.sum(axis=1, keepdims=True)

    def predict(self, index: np.ndarray) -> np.ndarray:
        """Most probable range index per sample."""
        return np.argmax(self.log_likelihood(index), axis=1)

    def to_model(self):
        """As ``shared.calibration.ForceIndexModel`` (for the calibration file)."""
        from shared.calibration import ForceIndexModel
        return ForceIndexModel(self.labels, np.asarray(self.means).tolist(), np.asarray(self.stds).tolist())

    @classmethod
    def from_model(cls, model) -> "ForceRangeClassifier":
        return cls(tuple(model.labels), np.asarray(model.means, dtype=float), np.asarray(model.stds, dtype=float))


def confusion_matrix(true_ranges: np.ndarray, estimated: np.ndarray, n: int = 3) -> np.ndarray:
    """P(estimated | true): rows the true range, columns the estimate, rows summing to 1
    (as Tables 5.3-5.4 read; a row without samples is NaN)."""
    t, e = np.asarray(true_ranges), np.asarray(estimated)
    if t.shape != e.shape:
        raise ValueError("true_ranges and estimated must have one shape")
    counts = np.zeros((n, n))
    np.add.at(counts, (t, e), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return counts / counts.sum(axis=1, keepdims=True)


def format_confusion(P: np.ndarray, reference: np.ndarray | None = None, title: str = "",
                     reference_title: str = "thesis") -> str:
    """The confusion matrix as text, beside a reference one (e.g. Table 5.3) when given."""
    names = [SHORT[k] for k in LABELS]
    head = "true\\est " + " ".join(f"{n:>5}" for n in names)
    lines = [f"{title:<27}" + (f"   {reference_title}" if reference is not None else ""), head
             + ("   " + " ".join(f"{n:>5}" for n in names) if reference is not None else "")]
    for i, n in enumerate(names):
        row = f"{n:>8} " + " ".join(f"{v:5.2f}" for v in P[i])
        if reference is not None:
            row += "   " + " ".join(f"{v:5.2f}" for v in np.asarray(reference)[i])
        lines.append(row)
    return "\n".join(lines)
