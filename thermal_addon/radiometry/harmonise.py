"""The survey's harmonisation, composed: [thermal] harmonise chooses offsets alone (offsets.py)
or offsets with shading (shading.py). Harmonisation is what every bake runs (meshes and point
clouds, the CLI and the Bake panel); each held-out twin of `thermal validate` uses
harmonise_samples."""

from __future__ import annotations

import numpy as np

from .offsets import TIMED_MODES, capture_times, fill_offsets, fuse, kept_samples, view_offsets
from .shading import fill_shading, sample_bases, shaded, view_shading


def harmonise_samples(mode: str, samples, positions, modes, seconds=None, bases=None):
    """(fusion, offsets, shading) for [thermal] harmonise = mode: each view's offset against the
    others (and with "shading" its shading across the frame, shading.py), estimated from the kept
    samples and removed before the final fusion (a view without an estimate: see fill_offsets).
    seconds: the views' capture seconds (the timed modes); bases: the shading terms at their
    samples (shading.sample_bases, for "shading"); shading is None unless mode is "shading";
    "none" fuses the samples as they are. positions: (n, 3), where each sample index lies."""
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


class Harmonisation:
    """The survey's harmonisation of one bake, composed once for every bake (mesh or points, the
    CLI or the Bake panel): it keeps each view's samples as the bake streams them (keep, as the
    bake's on_view), then fuses them again with each view's offset (and shading) removed (apply).

    seconds: the views' capture times, for the timed modes; read from the images' EXIF when not
    given (the panel gives its projectors' own)."""

    def __init__(self, mode: str, views, seconds=None, then=None):
        self.mode, self.views, self.then = mode, list(views), then
        self.samples = []
        self.seconds = seconds
        if mode in TIMED_MODES and seconds is None:  # before any view is baked: a missing time stops here
            self.seconds = capture_times(self.views, mode)

    def keep(self, view, seen, idx, value, weight, cos) -> None:
        if self.mode != "none":
            self.samples.append(kept_samples(idx, value, weight, cos))
        if self.then is not None:
            self.then(view, seen, idx, value, weight, cos)

    def apply(self, result):
        """result (a bake's, with .fusion, .positions and .views records) harmonised in place;
        returns each view's offset (zeros with harmonise = "none", the fusion left as it is)."""
        if self.mode == "none":
            return np.zeros(len(self.views))
        bases = sample_bases(self.views, result.positions, self.samples) if self.mode == "shading" else None
        result.fusion, offsets, shading = harmonise_samples(self.mode, self.samples, result.positions,
                                                            result.fusion.modes, self.seconds, bases)
        record_harmonisation(result.views, offsets, shading)
        self.samples = []  # the bake's largest arrays after the fusion: not kept past it
        return offsets
