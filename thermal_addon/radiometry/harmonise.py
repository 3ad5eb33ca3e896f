"""The survey's harmonisation, composed: [thermal] harmonise chooses offsets alone (harmonise.py)
or offsets with shading (shading.py); the bakes of meshes and of point clouds, and each held-out
twin of `thermal validate`, use it."""

from __future__ import annotations

import numpy as np

from .offsets import TIMED_MODES, capture_times, fill_offsets, fuse, view_offsets
from .shading import fill_shading, sample_bases, shaded, view_shading


def harmonised(mode: str, views, samples, positions, modes):
    """(fusion, offsets, shading) for [thermal] harmonise = mode: each view's offset against the
    others (and with "shading" its shading across the frame, shading.py), estimated from the kept
    samples and removed before the final fusion (a view without an estimate: see fill_offsets).
    shading is None unless mode is "shading". positions: (n, 3), where each sample index lies."""
    seconds = capture_times(views, mode) if mode in TIMED_MODES else None
    bases = sample_bases(views, positions, samples) if mode == "shading" else None
    return harmonise_samples(mode, samples, positions, modes, seconds, bases)


def harmonise_samples(mode: str, samples, positions, modes, seconds=None, bases=None):
    """harmonised() with the views' capture seconds (the timed modes) and shading terms at their
    samples (shading.sample_bases, for "shading") given; "none" fuses the samples as they are."""
    n = len(positions)
    if mode == "none":
        offsets = np.zeros(len(samples))
        return fuse(samples, offsets, n, modes), offsets, None
    if mode != "shading":
        offsets = fill_offsets(mode, view_offsets(samples, n), seconds)
        return fuse(samples, offsets, n, modes), offsets, None
    offsets, shading = view_shading(samples, bases, positions)
    offsets, shading = fill_offsets(mode, offsets, seconds), fill_shading(shading, seconds)
    return fuse(shaded(samples, bases, shading), offsets, n, modes), offsets, shading


def record_harmonisation(records, offsets, shading) -> None:
    """Each view record's offset (and shading, with harmonise = "shading"), for report.json."""
    for k, record in enumerate(records):
        record.offset = float(offsets[k])
        record.shading = [] if shading is None else [float(c) for c in shading[k]]
