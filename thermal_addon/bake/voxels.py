"""Sparse voxel hashing of surface samples: neighbourhoods and connectivity in 3D.

Texels of one surface lie on many UV charts; what is next to what is a question for 3D, not for
the texture. Samples are binned into cubic cells (keys in one int64), and neighbour cells are
found by binary search in the sorted keys, so memory stays linear in the number of samples.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..base.compiled import compiled_kernels

_BITS = 21
_MASK = (1 << _BITS) - 1
OFFSETS_27 = np.array(list(itertools.product((-1, 0, 1), repeat=3)), np.int64)
# half of the 26 neighbours (the other half are their mirror images): enough for undirected edges
OFFSETS_13 = np.array([o for o in OFFSETS_27 if tuple(o) > (0, 0, 0)], np.int64)


def cell_coordinates(points: np.ndarray, size: float) -> np.ndarray:
    ijk = np.floor(np.asarray(points, np.float64) / size).astype(np.int64)
    ijk -= ijk.min(axis=0) - 1  # >= 1, so the -1 neighbour offsets stay non-negative
    if ijk.size and ijk.max() >= _MASK:
        raise ValueError(f"cells of {size} m are too small for a surface this large")
    return ijk


def keys_of(ijk: np.ndarray) -> np.ndarray:
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


def find(sorted_keys: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Index of each query key in sorted_keys, -1 where absent."""
    pos = np.searchsorted(sorted_keys, query)
    pos = np.minimum(pos, len(sorted_keys) - 1)
    hit = sorted_keys[pos] == query
    return np.where(hit, pos, -1)


def near_other_label(points: np.ndarray, labels: np.ndarray, size: float, compiled=True) -> np.ndarray:
    """True for samples with a differently labelled sample in their own or a neighbouring cell of
    `size` (so every sample closer than `size` to another label is flagged; none beyond 2*sqrt(3)*size).
    compiled: the merge loop (kernels.near_other_cells) where numba runs, else the numpy passes
    below (the same flags: tests/test_components.py)."""
    if len(points) == 0:
        return np.zeros(0, bool)
    keys = keys_of(cell_coordinates(points, size))
    kernels = compiled_kernels() if compiled else None
    if kernels is not None:
        # a neighbour's key is the cell's own plus a constant: no coordinate leaves its 21 bits
        # (cell_coordinates keeps them in 1 .. 2^21 - 2)
        deltas = keys_of(OFFSETS_27 + 1) - keys_of(np.ones((1, 3), np.int64))
        deltas = deltas[np.any(OFFSETS_27 != 0, axis=1)]
        order = np.argsort(keys, kind="stable")
        flagged = np.empty(len(keys), bool)
        kernels.near_other_cells(keys[order], np.asarray(labels, np.int64)[order], deltas, flagged)
        out = np.empty(len(keys), bool)
        out[order] = flagged
        return out
    cells, inverse = np.unique(keys, return_inverse=True)
    lo = np.full(len(cells), np.iinfo(np.int64).max)
    hi = np.full(len(cells), np.iinfo(np.int64).min)
    labels = np.asarray(labels, np.int64)
    np.minimum.at(lo, inverse, labels)
    np.maximum.at(hi, inverse, labels)
    ijk = np.stack([(cells >> (2 * _BITS)) & _MASK, (cells >> _BITS) & _MASK, cells & _MASK], axis=1)
    own = np.where(lo == hi, lo, -1)  # a cell holding two labels is a boundary for both
    flagged = own < 0
    for offset in OFFSETS_27:
        if not offset.any():
            continue
        j = find(cells, keys_of(ijk + offset))
        there = j >= 0
        flagged[there] |= (lo[j[there]] != own[there]) | (hi[j[there]] != own[there])
    return flagged[inverse]


def connected_cells(points: np.ndarray, size: float) -> np.ndarray:
    """Label of each sample: samples whose cells touch (26-neighbourhood) share a label (0..n-1)."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    keys = keys_of(cell_coordinates(points, size))
    cells, inverse = np.unique(keys, return_inverse=True)
    ijk = np.stack([(cells >> (2 * _BITS)) & _MASK, (cells >> _BITS) & _MASK, cells & _MASK], axis=1)
    a, b = [], []
    for offset in OFFSETS_13:
        j = find(cells, keys_of(ijk + offset))
        there = np.flatnonzero(j >= 0)
        a.append(there)
        b.append(j[there])
    labels = connected_components(len(cells), np.concatenate(a), np.concatenate(b))
    return labels[inverse]


def connected_components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Connected components of an undirected graph (edges a[i]-b[i]) as labels 0..k-1.

    Min-label propagation with pointer jumping: each round hooks every edge's larger root onto
    the smaller one, then compresses paths; a handful of rounds even for long chains.
    """
    parent = np.arange(n)
    while True:
        ra, rb = parent[a], parent[b]
        lo, hi = np.minimum(ra, rb), np.maximum(ra, rb)
        moved = lo != hi
        if not moved.any():
            break
        np.minimum.at(parent, hi[moved], lo[moved])
        while True:  # pointer jumping until every node points at a root
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand
    _, labels = np.unique(parent, return_inverse=True)
    return labels
