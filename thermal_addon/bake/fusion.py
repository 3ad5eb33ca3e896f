"""Streaming multi-view fusion per texel: mean, weighted mean, median, min, max; count, std, best cos.

Views arrive one at a time as (texel indices, values, edge weights, incidence cosines), so memory
holds the accumulators, not the views. The exact median keeps each texel's values in a dense
float32 stack that grows only as deep as the most-seen texel needs, up to MEDIAN_EXACT_VIEWS (a
texel's first min(robust_count, MEDIAN_EXACT_VIEWS) slots hold its values, the rest were never
written);
beyond that, each texel keeps a uniform random sample of MEDIAN_EXACT_VIEWS of its values
(reservoir sampling, seeded), so the median becomes the median of a 64-value sample: a
documented approximation whose error shrinks like 1/sqrt(64) of the spread of that texel's values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.compiled import KERNEL_LOCK, compiled_kernels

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
MEDIAN_BLOCK = 8  # median slots allocated at a time (MEDIAN_EXACT_VIEWS is a multiple)
MEDIAN_CHUNK = 1 << 16  # texels whose medians are taken together (a few MB of the stack at a time)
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
        # the median's values, MEDIAN_BLOCK slots at a time: (slots, texels) blocks, added as the
        # most-seen texel needs them, so that nothing is ever copied to grow, and one view's values
        # (mostly the same slot for neighbouring texels) land in neighbouring memory. The blocks are
        # left unwritten (np.empty): robust_count says which slots hold values, so the memory that
        # is paged in is the memory that holds values (on a machine that pages fresh memory in
        # slowly, filling a 2048^2 block with NaN cost as much as ten views' projection)
        self.blocks = [] if "median" in modes else None
        self._deepest = 0  # the most values any texel's slots hold
        self.rng = np.random.default_rng(seed)

    def add(self, idx, values, weights, cosines):
        """One view's samples: idx its distinct texels (a view samples a texel once), and each one's
        value, edge weight and incidence cosine."""
        idx = np.asarray(idx, dtype=np.int64)
        v = np.asarray(values, np.float64)
        w = np.asarray(weights, np.float64)
        c = np.asarray(cosines, np.float64)
        kernels = compiled_kernels()
        if kernels is None:
            ridx, rv = self._accumulate(idx, v, w, c)
            if self.blocks is not None:
                self._push_median(ridx, rv)
            self.robust_count[ridx] += 1
            return
        # the same sums in one compiled loop (kernels.accumulate), the median's slots and the
        # robust counts in another (kernels.push_values)
        robust = np.empty(len(idx), np.bool_)
        with KERNEL_LOCK:
            kernels.accumulate(idx, v, w, c, ROBUST_MIN_WEIGHT, self.count, self.sum_w, self.sum_wv,
                               self.sum_wv2, self.sum_wc, self.sum_wcv, self.best_cos, self.vmin, self.vmax, robust)
        if self.blocks is None:
            self.robust_count[idx[robust]] += 1
            return
        self._grow_blocks()
        full_slot = np.empty(len(idx), np.int64)
        with KERNEL_LOCK:
            # a chunk of the samples per thread: a scatter bound by memory, which two cores share
            chunk_deepest = np.zeros(max(1, kernels.numba.get_num_threads()), np.int64)
            kernels.push_values(idx, v, robust, self.robust_count, tuple(self.blocks), MEDIAN_EXACT_VIEWS,
                                full_slot, chunk_deepest)
        self._deepest = max(self._deepest, int(chunk_deepest.max()))
        full_at = np.flatnonzero(full_slot >= 0)  # in the samples' order, as the reservoir draws them
        self._reservoir(idx[full_at], full_slot[full_at], v[full_at].astype(np.float32))

    def _accumulate(self, idx, v, w, c):
        """kernels.accumulate as numpy passes: (texels, float32 values) of the robust samples."""
        use = w > 0
        idx, v, w, c = idx[use], v[use], w[use], c[use]
        self.count[idx] += 1
        self.sum_w[idx] += w
        self.sum_wv[idx] += w * v
        self.sum_wv2[idx] += w * v * v
        self.sum_wc[idx] += w * c
        self.sum_wcv[idx] += w * c * v
        # a view holds one sample per texel (the += above rely on it too), so plain indexing does
        # what np.maximum.at would, at a fraction of its time
        self.best_cos[idx] = np.maximum(self.best_cos[idx], c.astype(np.float32))
        robust = w >= ROBUST_MIN_WEIGHT
        ridx, rv = idx[robust], v[robust].astype(np.float32)
        self.vmin[ridx] = np.minimum(self.vmin[ridx], rv)
        self.vmax[ridx] = np.maximum(self.vmax[ridx], rv)
        return ridx, rv

    @property
    def stack(self) -> np.ndarray | None:
        """(texels, slots) float32: each texel's median values so far (NaN: empty slots)."""
        if self.blocks is None:
            return None
        if not self.blocks:
            return np.zeros((self.n, 0), np.float32)
        stack = np.concatenate(self.blocks).T
        return np.where(np.arange(stack.shape[1]) < self._held()[:, None], stack, np.float32(np.nan))

    def _held(self) -> np.ndarray:
        """How many of each texel's median slots hold values."""
        return np.minimum(self.robust_count, MEDIAN_EXACT_VIEWS)

    def _median(self) -> np.ndarray:
        """The median of each texel's held values (NaN where none), MEDIAN_CHUNK texels at a time:
        compiled (kernels.median_columns) or numpy's sort; both are nanmedian's numbers."""
        out = np.full(self.n, np.nan, np.float32)
        if not self.blocks:
            return out
        held = self._held()
        depth = len(self.blocks) * MEDIAN_BLOCK
        kernels = compiled_kernels()
        buffer = np.empty((depth, min(self.n, MEDIAN_CHUNK)), np.float32)
        for lo in range(0, self.n, MEDIAN_CHUNK):
            hi = min(lo + MEDIAN_CHUNK, self.n)
            values = buffer[:, :hi - lo]
            np.concatenate([b[:, lo:hi] for b in self.blocks], out=values)
            if kernels is not None:
                with KERNEL_LOCK:
                    kernels.median_columns(values, held[lo:hi], out[lo:hi])
            else:
                out[lo:hi] = _median_of_held(values, held[lo:hi])
        return out

    def _put(self, idx, slot, v):
        for block in np.unique(slot // MEDIAN_BLOCK):
            at = np.flatnonzero(slot // MEDIAN_BLOCK == block)
            self.blocks[block][slot[at] % MEDIAN_BLOCK, idx[at]] = v[at]

    def _grow_blocks(self):
        # a view adds one value per texel: no texel needs more slots than the deepest one had, plus one
        need = min(self._deepest + 1, MEDIAN_EXACT_VIEWS)
        while len(self.blocks) * MEDIAN_BLOCK < need:
            self.blocks.append(np.empty((MEDIAN_BLOCK, self.n), np.float32))

    def _push_median(self, idx, v):
        """kernels.push_values' slots as numpy passes, for the robust samples (idx, float32 v)."""
        self._grow_blocks()
        slot = self.robust_count[idx].astype(np.int64)  # how many values this texel held before
        room = slot < MEDIAN_EXACT_VIEWS
        self._put(idx[room], slot[room], v[room])
        self._deepest = max(self._deepest, int(slot[room].max(initial=-1)) + 1)
        self._reservoir(idx[~room], slot[~room], v[~room])

    def _reservoir(self, idx, held, v):
        """Reservoir sampling for texels whose slots are full (held values each before this one):
        keep the new value with p = K / (held + 1), in a slot drawn uniformly."""
        if held.size:
            j = (self.rng.random(held.size) * (held + 1)).astype(np.int64)
            keep = j < MEDIAN_EXACT_VIEWS
            self._put(idx[keep], j[keep], v[keep])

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
                value, n = self._median(), self.robust_count
        ok = n >= min_views
        value = np.where(ok, value, np.nan).astype(np.float32)
        std = np.where(ok, np.sqrt(var), np.nan).astype(np.float32)
        return FusedTexels(value, np.where(ok, n, 0).astype(np.int32), std, self.best_cos.copy())

    @property
    def nbytes(self) -> int:
        arrays = [self.count, self.robust_count, self.sum_w, self.sum_wv, self.sum_wv2, self.sum_wc, self.sum_wcv,
                  self.best_cos, self.vmin, self.vmax]
        return sum(a.nbytes for a in arrays) + sum(b.nbytes for b in self.blocks or [])


def _median_of_held(values: np.ndarray, held: np.ndarray) -> np.ndarray:
    """kernels.median_columns as numpy passes: per column of values (slots, texels), the median of
    its first held slots without their NaN ones (NaN sorts last), NaN where none is left."""
    rows = values.T.copy()
    rows[np.arange(rows.shape[1]) >= held[:, None]] = np.nan
    rows.sort(axis=1)
    c = np.count_nonzero(~np.isnan(rows), axis=1)
    lo = np.take_along_axis(rows, np.maximum(c - 1, 0)[:, None] // 2, axis=1)[:, 0]
    hi = np.take_along_axis(rows, np.minimum(c // 2, rows.shape[1] - 1)[:, None], axis=1)[:, 0]
    return np.where(c > 0, (lo + hi) / np.float32(2), np.float32(np.nan))
