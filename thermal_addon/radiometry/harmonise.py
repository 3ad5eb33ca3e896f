"""The survey's harmonisation, composed: [thermal] harmonise chooses offsets alone (offsets.py)
or offsets with shading (shading.py). Harmonisation is what every bake runs (meshes and point
clouds, the CLI and the Bake panel); each held-out twin of `thermal validate` uses
harmonise_samples.

The estimates need no capture times; the timed modes' drift in time (from the images' EXIF, or
[thermal] capture_times) only fills in the views that share too little with the others."""

from __future__ import annotations

import numpy as np

from .offsets import TIMED_MODES, fill_offsets, fuse, kept_samples, known_capture_times, view_offsets
from .shading import WARM_PASSES, fill_shading, sample_bases, shaded, view_shading

READ_TIMES = "read"  # Harmonisation's seconds: read them from the CSV or the images (the CLI's bake)


def harmonise_samples(mode: str, samples, positions, modes, seconds=None, bases=None, start=None, warn=None):
    """(fusion, offsets, shading) for [thermal] harmonise = mode: each view's offset against the
    others (and with "shading" its shading across the frame, shading.py), estimated from the kept
    samples and removed before the final fusion (a view without an estimate: see fill_offsets).
    seconds: the views' capture seconds (the timed modes; None: none known); bases: the shading
    terms at their samples (shading.sample_bases, for "shading"); start: (offsets, shading) to
    begin the shading's passes from (view_shading); warn(message): told of views a timed mode
    without times cannot estimate. shading is None unless mode is "shading"; "none" fuses the
    samples as they are. positions: (n, 3), where each sample index lies."""
    n = len(positions)
    if mode == "none":
        offsets = np.zeros(len(samples))
        return fuse(samples, offsets, n, modes), offsets, None
    if mode != "shading":
        estimated = view_offsets(samples, n)
        _say_unestimated(mode, estimated, seconds, warn)
        offsets = fill_offsets(mode, estimated, seconds)
        return fuse(samples, offsets, n, modes), offsets, None
    offsets, shading = (view_shading(samples, bases, positions) if start is None else
                        view_shading(samples, bases, positions, passes=WARM_PASSES, start=start))
    _say_unestimated(mode, offsets, seconds, warn)
    offsets, shading = fill_offsets(mode, offsets, seconds), fill_shading(shading, seconds)
    return fuse(shaded(samples, bases, shading), offsets, n, modes), offsets, shading


def _say_unestimated(mode: str, offsets, seconds, warn) -> None:
    """A timed mode without capture times gives a view it cannot estimate the survey's level
    (offset 0, no shading) instead of the drift at its time: said, with how many."""
    missing = int(np.sum(~np.isfinite(offsets)))
    if warn is not None and mode in TIMED_MODES and seconds is None and missing and missing < len(offsets):
        warn(f"harmonise = '{mode}': {missing} of {len(offsets)} views share too little with the others for an "
             "estimate and, without capture times, keep the survey's level (offset 0, no shading); "
             "[thermal] capture_times gives their drift in time")


def record_harmonisation(records, offsets, shading) -> None:
    """Each view record's offset (and shading, with harmonise = "shading"), for report.json."""
    for k, record in enumerate(records):
        record.offset = float(offsets[k])
        record.shading = [] if shading is None else [float(c) for c in shading[k]]


class Harmonisation:
    """The survey's harmonisation of one bake, composed once for every bake (mesh or points, the
    CLI or the Bake panel): it keeps each view's samples as the bake streams them (keep, as the
    bake's on_view), then fuses them again with each view's offset (and shading) removed (apply).

    seconds: the views' capture times for the timed modes (None: none known); READ_TIMES reads
    them from times_csv ([thermal] capture_times) or the images' EXIF where they have them (the
    panel gives its projectors' own). warnings: what apply found to say."""

    def __init__(self, mode: str, views, seconds=READ_TIMES, then=None, times_csv=None):
        self.mode, self.views, self.then = mode, list(views), then
        self.samples, self.warnings = [], []
        if isinstance(seconds, str):  # READ_TIMES; before any view is baked: a bad CSV stops here
            seconds = known_capture_times(self.views, mode, times_csv) if mode in TIMED_MODES else None
        self.seconds = seconds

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
                                                            result.fusion.modes, self.seconds, bases,
                                                            warn=self.warnings.append)
        record_harmonisation(result.views, offsets, shading)
        self.samples = []  # the bake's largest arrays after the fusion: not kept past it
        return offsets
