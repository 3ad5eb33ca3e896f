"""The samples a harmonisation fit is told from: beyond a budget, a fixed subset of whole texels.

A view's offset and shading are six numbers and a camera's flat field two: a hundred thousand
samples of a view tell them as well as its millions at a fine texture (the estimates' error is
the scene's and the sensor's, which a finer texture does not average away: four texels of one
image pixel repeat that pixel's value), while every pass of the fit costs the samples it holds.
So the fits take, beyond a budget, the samples of a fixed subset of texels: whole texels, so
that what the views share stays shared, and the same texels in every run and every fit of a run
(a hash of the texel index), so the bake's fit and each held-out fit of `thermal validate` see
the same subset. The fusion that follows uses every sample.
"""

from __future__ import annotations

import numpy as np

# Knuth's multiplicative hash: neighbouring texel indices land far apart in 0..2^32, so the
# subset is spread evenly over the texture rather than in stripes of the UV layout
_HASH = np.uint64(2654435761)
_SPAN = 2 ** 32


def texel_mask(idx, fraction: float) -> np.ndarray:
    """True for the texel indices idx that lie in the subset holding about `fraction` of all texels."""
    if fraction >= 1.0:
        return np.ones(len(idx), bool)
    cut = np.uint64(int(_SPAN * max(fraction, 0.0)))
    return ((np.asarray(idx, np.uint64) * _HASH) % np.uint64(_SPAN)) < cut


def subset_fraction(samples, max_samples: int) -> float:
    """The fraction of texels whose samples number about max_samples (1: all of them fit)."""
    total = sum(len(s[0]) for s in samples)
    return 1.0 if total <= max_samples else max_samples / total


def texel_subset(samples, per_view=(), fraction: float = 1.0):
    """(samples, per_view) cut to the texels of the subset holding `fraction` of them: samples as
    kept_samples makes them (idx, value, weight, cos) per view; per_view: lists of arrays aligned
    with each view's samples (the shading bases, the flat field's terms) cut alike. fraction 1:
    everything as it is."""
    if fraction >= 1.0:
        return samples, tuple(per_view)
    keep = [texel_mask(s[0], fraction) for s in samples]
    cut = [tuple(np.asarray(x)[k] for x in s) for s, k in zip(samples, keep)]
    return cut, tuple(None if arrays is None else [np.asarray(a)[k] for a, k in zip(arrays, keep)]
                      for arrays in per_view)


def at_texels(samples, per_view, texels, n_texels: int):
    """(samples, per_view) of only the texels `texels` (distinct indices below n_texels), their
    indices renumbered to positions in `texels`: what a fusion of just those texels takes (a
    held-out view's twin needs the texels the view sees, not the whole texture)."""
    texels = np.asarray(texels, np.int64)
    where = np.full(n_texels, -1, np.int32 if n_texels < 2 ** 31 else np.int64)
    where[texels] = np.arange(texels.size)
    cut, rest = [], [[] if arrays is not None else None for arrays in per_view]
    for k, s in enumerate(samples):
        at = where[np.asarray(s[0], np.int64)]
        keep = at >= 0
        cut.append((at[keep].astype(np.int32),) + tuple(np.asarray(x)[keep] for x in s[1:]))
        for out, arrays in zip(rest, per_view):
            if out is not None:
                out.append(np.asarray(arrays[k])[keep])
    return cut, tuple(rest)
