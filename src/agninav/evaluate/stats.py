"""Bootstrap percentile intervals for trial rates (DESIGN.md section 5)."""

from __future__ import annotations

import numpy as np


def bootstrap_interval(
    hits: np.ndarray, *, resamples: int = 10_000, level: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``hits`` (one bool or 0/1 per trial).

    The trials are resampled with replacement ``resamples`` times (B = 10,000 by default); the interval holds
    the central ``level`` share of the resampled means. Fewer than two trials give (nan, nan): one trial has no
    spread to resample, and its "interval" would be the point itself.
    """
    hits = np.asarray(hits, dtype=np.float64)
    if hits.size < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = rng.choice(hits, size=(resamples, hits.size), replace=True).mean(axis=1)
    tail = (1 - level) / 2 * 100
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return float(lo), float(hi)
