"""Weighted percentiles and medians (each sample counts by its weight: a texel's area, a face's).

numpy's percentile takes weights only as of numpy 2 (its method="inverted_cdf"), and the project
runs on numpy 1 (Blender's), so the few lines are here. A sample's rank is read off the running
sum of the weights in value order; `ranked` makes that order once, so a caller asking for several
quantities of one set of samples (a component's percentiles, then its median for the anomalies)
sorts it once.
"""

from __future__ import annotations

import numpy as np


def ranked(values: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the values sorted, the running sum of their weights in that order)."""
    order = np.argsort(values)
    return values[order], np.cumsum(weights[order])


def weighted_percentiles(values, weights, qs, rank=None) -> list[float]:
    """The smallest value at or above q % of the total weight, for each q in qs; rank: ranked()'s
    pair of these samples, when made already."""
    v, cw = rank if rank is not None else ranked(values, weights)
    cw = cw / cw[-1]
    return [float(v[min(np.searchsorted(cw, q / 100.0), len(v) - 1)]) for q in qs]


def weighted_median(values, weights, rank=None) -> float:
    """The smallest value at or above half the total weight; rank as weighted_percentiles'."""
    v, cw = rank if rank is not None else ranked(values, weights)
    return float(v[min(np.searchsorted(cw, cw[-1] / 2), len(v) - 1)])
