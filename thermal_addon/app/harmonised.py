"""The survey's harmonisation, composed: [thermal] harmonise chooses offsets alone (harmonise.py)
or offsets with shading (shading.py); the bakes of meshes and of point clouds, and each held-out
twin of `thermal validate`, use it."""

from __future__ import annotations

import numpy as np

from ..harmonise import TIMED_MODES, fill_offsets, fuse, known_capture_times, view_offsets
from ..shading import WARM_PASSES, fill_shading, sample_bases, shaded, view_shading
from .console import console


def harmonised(mode: str, views, samples, positions, modes, times_csv=None):
    """(fusion, offsets, shading) for [thermal] harmonise = mode: each view's offset against the
    others (and with "shading" its shading across the frame, shading.py), estimated from the kept
    samples and removed before the final fusion (a view without an estimate: see fill_offsets).
    shading is None unless mode is "shading". positions: (n, 3), where each sample index lies.
    The estimates need no capture times; the timed modes' drift in time (from the images' EXIF,
    or times_csv: [thermal] capture_times) only fills in the views that have none."""
    seconds = known_capture_times(views, mode, times_csv) if mode in TIMED_MODES else None
    bases = sample_bases(views, positions, samples) if mode == "shading" else None
    return harmonise_samples(mode, samples, positions, modes, seconds, bases)


def harmonise_samples(mode: str, samples, positions, modes, seconds=None, bases=None, start=None):
    """harmonised() with the views' capture seconds (the timed modes; None: the images carry
    none) and shading terms at their samples (shading.sample_bases, for "shading") given; "none"
    fuses the samples as they are. start: (offsets, shading) to begin the shading's passes from
    (view_shading)."""
    n = len(positions)
    if mode == "none":
        offsets = np.zeros(len(samples))
        return fuse(samples, offsets, n, modes), offsets, None
    if mode != "shading":
        estimated = view_offsets(samples, n)
        _say_unestimated(mode, estimated, seconds)
        offsets = fill_offsets(mode, estimated, seconds)
        return fuse(samples, offsets, n, modes), offsets, None
    offsets, shading = (view_shading(samples, bases, positions) if start is None else
                        view_shading(samples, bases, positions, passes=WARM_PASSES, start=start))
    _say_unestimated(mode, offsets, seconds)
    offsets, shading = fill_offsets(mode, offsets, seconds), fill_shading(shading, seconds)
    return fuse(shaded(samples, bases, shading), offsets, n, modes), offsets, shading


def _say_unestimated(mode: str, offsets, seconds) -> None:
    """A timed mode without capture times gives a view it cannot estimate the survey's level
    (offset 0, no shading) instead of the drift at its time: said, with how many."""
    missing = int(np.sum(~np.isfinite(offsets)))
    if mode in TIMED_MODES and seconds is None and missing and missing < len(offsets):
        console.warn(f"harmonise = '{mode}': {missing} of {len(offsets)} views share too little with the others for "
                     "an estimate and, without capture times, keep the survey's level (offset 0, no shading); "
                     "[thermal] capture_times gives their drift in time")


def record_harmonisation(records, offsets, shading) -> None:
    """Each view record's offset (and shading, with harmonise = "shading"), for report.json."""
    for k, record in enumerate(records):
        record.offset = float(offsets[k])
        record.shading = [] if shading is None else [float(c) for c in shading[k]]
