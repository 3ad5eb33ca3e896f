"""Streaming multi-view fusion per texel: mean, weighted mean, median, min, max; count, std, best cos.

Views arrive one at a time as (texel indices, values, edge weights, incidence cosines), so memory
holds the accumulators, not the views. The exact median keeps each texel's values in a dense
float32 stack that grows only as deep as the most-seen texel needs, up to MEDIAN_EXACT_VIEWS;
beyond that, each texel keeps a uniform random sample of MEDIAN_EXACT_VIEWS of its values
(reservoir sampling, seeded), so the median becomes the median of a 64-value sample: a
documented approximation whose error shrinks like 1/sqrt(64) of the spread of that texel's values.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

# The fusion modes (survey, CLI, Blender enum): label and description of each.
MODE_INFO = {
    "mean": ("Mean", "Average of all views"),
    "weighted": ("Weighted", "Average weighted by incidence cosine and edge weight"),
    "median": ("Median", "Median of all views (removes reflections)"),
    "min": ("Minimum", "Coldest view (removes sun reflections)"),
    "max": ("Maximum", "Hottest view"),
}
MODES = tuple(MODE_INFO)
MEDIAN_EXACT_VIEWS = 64
ROBUST_MIN_WEIGHT = 0.5  # median/min/max use samples whose edge weight is at least this


@dataclass
class FusedTexels:
    value: np.ndarray  # float32, NaN where fewer than min_views
    count: np.ndarray  # int32: views fused
    std: np.ndarray  # float32: weighted standard deviation of the fused samples
    best_cos: np.ndarray  # float32: largest incidence cosine among fused views


class Fusion:
    def __init__(self, n_texels: int, modes=MODES, seed: int = 0):
        unknown = set(modes) - set(MODES)
        if unknown:
            raise ValueError(f"unknown fusion modes: {sorted(unknown)}")
        self.n = n_texels
        self.modes = tuple(modes)
        self.count = np.zeros(n_texels, np.int32)
        self.robust_count = np.zeros(n_texels, np.int32)
        self.sum_w = np.zeros(n_texels, np.float64)
        self.sum_wv = np.zeros(n_texels, np.float64)
        self.sum_wv2 = np.zeros(n_texels, np.float64)
        self.sum_wc = np.zeros(n_texels, np.float64)
        self.sum_wcv = np.zeros(n_texels, np.float64)
        self.best_cos = np.zeros(n_texels, np.float32)
        self.vmin = np.full(n_texels, np.inf, np.float32)
        self.vmax = np.full(n_texels, -np.inf, np.float32)
        self.stack = np.zeros((n_texels, 0), np.float32) if "median" in modes else None
        self.rng = np.random.default_rng(seed)

    def add(self, idx, values, weights, cosines):
        idx = np.asarray(idx, dtype=np.int64)
        v = np.asarray(values, np.float64)
        w = np.asarray(weights, np.float64)
        c = np.asarray(cosines, np.float64)
        use = w > 0
        idx, v, w, c = idx[use], v[use], w[use], c[use]
        self.count[idx] += 1
        self.sum_w[idx] += w
        self.sum_wv[idx] += w * v
        self.sum_wv2[idx] += w * v * v
        self.sum_wc[idx] += w * c
        self.sum_wcv[idx] += w * c * v
        np.maximum.at(self.best_cos, idx, c.astype(np.float32))
        robust = w >= ROBUST_MIN_WEIGHT
        ridx, rv = idx[robust], v[robust].astype(np.float32)
        np.minimum.at(self.vmin, ridx, rv)
        np.maximum.at(self.vmax, ridx, rv)
        if self.stack is not None:
            self._push_median(ridx, rv)
        self.robust_count[ridx] += 1

    def _push_median(self, idx, v):
        slot = self.robust_count[idx].astype(np.int64)  # how many values this texel held before
        depth = self.stack.shape[1]
        need = int(slot.max(initial=-1)) + 1
        if need > depth and depth < MEDIAN_EXACT_VIEWS:
            grow = min(max(need, depth + 8), MEDIAN_EXACT_VIEWS) - depth
            self.stack = np.concatenate([self.stack, np.full((self.n, grow), np.nan, np.float32)], axis=1)
        room = slot < MEDIAN_EXACT_VIEWS
        self.stack[idx[room], slot[room]] = v[room]
        # reservoir sampling for texels beyond the budget: keep the new value with p = K / (n + 1)
        full = ~room
        if full.any():
            j = (self.rng.random(int(full.sum())) * (slot[full] + 1)).astype(np.int64)
            keep = j < MEDIAN_EXACT_VIEWS
            self.stack[idx[full][keep], j[keep]] = v[full][keep]

    def result(self, mode: str, min_views: int = 1) -> FusedTexels:
        if mode not in self.modes:
            raise ValueError(f"fusion mode {mode!r} was not accumulated")
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.sum_wv / self.sum_w
            var = np.maximum(self.sum_wv2 / self.sum_w - mean * mean, 0.0)
            if mode == "mean":
                value, n = mean, self.count
            elif mode == "weighted":
                value, n = self.sum_wcv / self.sum_wc, self.count
            elif mode == "min":
                value, n = self.vmin.astype(np.float64), self.robust_count
            elif mode == "max":
                value, n = self.vmax.astype(np.float64), self.robust_count
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: texels no view saw
                    value = np.nanmedian(self.stack, axis=1) if self.stack.shape[1] else np.full(self.n, np.nan)
                n = self.robust_count
        ok = n >= min_views
        value = np.where(ok, value, np.nan).astype(np.float32)
        std = np.where(ok, np.sqrt(var), np.nan).astype(np.float32)
        return FusedTexels(value, np.where(ok, n, 0).astype(np.int32), std, self.best_cos.copy())

    @property
    def nbytes(self) -> int:
        arrays = [self.count, self.robust_count, self.sum_w, self.sum_wv, self.sum_wv2, self.sum_wc, self.sum_wcv,
                  self.best_cos, self.vmin, self.vmax]
        return sum(a.nbytes for a in arrays) + (self.stack.nbytes if self.stack is not None else 0)
