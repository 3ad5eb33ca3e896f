"""The survey's harmonisation, composed: [thermal] harmonise chooses offsets alone (harmonise.py)
or offsets with shading (shading.py); the bakes of meshes and of point clouds both use it."""

from __future__ import annotations

from ..harmonise import TIMED_MODES, capture_times, fill_offsets, fuse, view_offsets
from ..shading import fill_shading, sample_bases, shaded, view_shading


def harmonised(mode: str, views, samples, positions, modes):
    """(fusion, offsets, shading) for [thermal] harmonise = mode ("offset", "smooth" or "shading"):
    each view's offset against the others (and with "shading" its shading across the frame,
    shading.py), estimated from the kept samples and removed before the final fusion (a view
    without an estimate: see fill_offsets). shading is None unless mode is "shading".
    positions: (n, 3), where each sample index lies."""
    n = len(positions)
    seconds = capture_times(views, mode) if mode in TIMED_MODES else None
    if mode != "shading":
        offsets = fill_offsets(mode, view_offsets(samples, n), seconds)
        return fuse(samples, offsets, n, modes), offsets, None
    bases = sample_bases(views, positions, samples)
    offsets, shading = view_shading(samples, bases, positions)
    offsets, shading = fill_offsets("smooth", offsets, seconds), fill_shading(shading, seconds)
    return fuse(shaded(samples, bases, shading), offsets, n, modes), offsets, shading
