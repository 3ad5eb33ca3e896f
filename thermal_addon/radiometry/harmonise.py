"""The survey's harmonisation, composed: [thermal] harmonise chooses offsets alone (offsets.py)
or offsets with shading (shading.py); every mode that estimates offsets also tries a flat field
common to each camera's views (flat_field.py), kept where the views show one. Harmonisation is
what every bake runs (meshes and point clouds, the CLI and the Bake panel); each held-out twin of
`thermal validate` uses harmonise_samples.

The estimates need no capture times; the timed modes' drift in time (from the images' EXIF, or
[thermal] capture_times) only fills in the views that share too little with the others."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .flat_field import FlatField, RadialSamples, flat_image, sample_radial, survey_flat_field
from .offsets import TIMED_MODES, OffsetSolver, fill_offsets, fuse, kept_samples, known_capture_times
from .shading import WARM_PASSES, fill_shading, sample_bases, sample_pixels, shaded, shading_image, view_shading

READ_TIMES = "read"  # Harmonisation's seconds: read them from the CSV or the images (the CLI's bake)


class Harmonised(NamedTuple):
    fusion: object
    offsets: np.ndarray
    shading: np.ndarray | None  # (V, 5) with harmonise = "shading", else None
    flat: FlatField | None  # None with harmonise = "none" or without the views' radial terms


def harmonise_samples(mode: str, samples, positions, modes, seconds=None, bases=None, start=None, warn=None,
                      radial: RadialSamples | None = None) -> Harmonised:
    """The fusion, offsets, shading and flat field for [thermal] harmonise = mode: each view's
    offset against the others (and with "shading" its shading across the frame, shading.py),
    estimated from the kept samples and removed before the final fusion (a view without an
    estimate: see fill_offsets). seconds: the views' capture seconds (the timed modes; None:
    none known); bases: the shading terms at their samples (shading.sample_bases, for
    "shading"); start: (offsets, shading) to begin the shading's passes from (view_shading);
    warn(message): told of views a timed mode without times cannot estimate; radial: the views'
    flat-field terms (flat_field.sample_radial): the flat field is fitted with the offsets first,
    and where the views show it (FlatField's rule) taken off before the offsets and shading are
    estimated. "none" fuses the samples as they are. positions: (n, 3), where each sample index lies."""
    n = len(positions)
    if mode == "none":
        offsets = np.zeros(len(samples))
        return Harmonised(fuse(samples, offsets, n, modes), offsets, None, None)
    solver = OffsetSolver(samples, n)  # built once: the flat field, the offsets and the shading's passes
    flat = None
    if radial is not None:
        flat = survey_flat_field(samples, radial, n, solver)
        if flat.any_estimated:
            samples = flat.flattened(samples, radial)
    if mode != "shading":
        estimated = solver.solve([s[1] for s in samples])
        _say_unestimated(mode, estimated, seconds, warn)
        offsets = fill_offsets(mode, estimated, seconds)
        return Harmonised(fuse(samples, offsets, n, modes), offsets, None, flat)
    offsets, shading = (view_shading(samples, bases, positions, solver=solver) if start is None else
                        view_shading(samples, bases, positions, passes=WARM_PASSES, start=start, solver=solver))
    _say_unestimated(mode, offsets, seconds, warn)
    offsets, shading = fill_offsets(mode, offsets, seconds), fill_shading(shading, seconds)
    return Harmonised(fuse(shaded(samples, bases, shading), offsets, n, modes), offsets, shading, flat)


def harmonisation_terms(mode: str, views, positions, samples):
    """(bases, radial) of the views' samples for harmonise = mode: the shading terms (for
    "shading", else None) and the flat-field terms (every mode but "none"), from one projection
    of the samples into their views."""
    if mode == "none":
        return None, None
    pixels = sample_pixels(views, positions, samples)
    bases = sample_bases(views, positions, samples, pixels) if mode == "shading" else None
    return bases, sample_radial(views, pixels)


def _say_unestimated(mode: str, offsets, seconds, warn) -> None:
    """A timed mode without capture times gives a view it cannot estimate the survey's level
    (offset 0, no shading) instead of the drift at its time: said, with how many."""
    missing = int(np.sum(~np.isfinite(offsets)))
    if warn is not None and mode in TIMED_MODES and seconds is None and missing and missing < len(offsets):
        warn(f"harmonise = '{mode}': {missing} of {len(offsets)} views share too little with the others for an "
             "estimate and, without capture times, keep the survey's level (offset 0, no shading); "
             "[thermal] capture_times gives their drift in time")


def as_the_twin_holds(values, width: int, height: int, offset: float = 0.0, shading=(), flat_field=(),
                      line=None) -> np.ndarray:
    """A view's image (height, width) as the twin's texels hold its values: the offset, shading
    and flat field its bake removed taken off (empty or zero: none), then the radiometric line
    (slope, intercept) from the views' values to the twin's, if any. float32. What an orthomosaic
    fills from, whether the views come from the survey's files or from the scene's projectors."""
    values = np.asarray(values, np.float64) - float(offset or 0.0)
    if len(shading) and any(shading):
        values = values - shading_image(shading, width, height)
    if len(flat_field) and any(flat_field):
        values = values - flat_image(flat_field, width, height)
    if line is not None:
        values = float(line[0]) * values + float(line[1])
    return values.astype(np.float32)


def record_harmonisation(records, offsets, shading, flat=None) -> None:
    """Each view record's offset (and shading, with harmonise = "shading", and the flat field it
    had taken off, where one was estimated), for report.json."""
    for k, record in enumerate(records):
        record.offset = float(offsets[k])
        record.shading = [] if shading is None else [float(c) for c in shading[k]]
        record.flat_field = ([float(c) for c in flat.coefficients(k)] if flat is not None and flat.any_estimated
                             else [])


class Harmonisation:
    """The survey's harmonisation of one bake, composed once for every bake (mesh or points, the
    CLI or the Bake panel): it keeps each view's samples as the bake streams them (keep, as the
    bake's on_view), then fuses them again with each view's offset (and shading, and the flat
    field where one is estimated) removed (apply).

    seconds: the views' capture times for the timed modes (None: none known); READ_TIMES reads
    them from times_csv ([thermal] capture_times) or the images' EXIF where they have them (the
    panel gives its projectors' own). warnings: what apply found to say; flat: the flat field
    apply estimated (None with harmonise = "none")."""

    def __init__(self, mode: str, views, seconds=READ_TIMES, then=None, times_csv=None):
        self.mode, self.views, self.then = mode, list(views), then
        self.samples, self.warnings, self.flat = [], [], None
        if isinstance(seconds, str):  # READ_TIMES; before any view is baked: a bad CSV stops here
            seconds = known_capture_times(self.views, mode, times_csv) if mode in TIMED_MODES else None
        self.seconds = seconds

    def keep(self, view, seen, idx, value, weight, cos) -> None:
        if self.mode != "none":
            self.samples.append(kept_samples(idx, value, weight, cos))
        if self.then is not None:
            self.then(view, seen, idx, value, weight, cos)

    def apply(self, result):
        """result (a bake's, with .fusion, .positions and .views records) harmonised in place, its
        .harmonisation the report's record of it; returns each view's offset (zeros with
        harmonise = "none", the fusion left as it is)."""
        if self.mode == "none":
            return np.zeros(len(self.views))
        bases, radial = harmonisation_terms(self.mode, self.views, result.positions, self.samples)
        done = harmonise_samples(self.mode, self.samples, result.positions, result.fusion.modes, self.seconds, bases,
                                 warn=self.warnings.append, radial=radial)
        result.fusion, self.flat = done.fusion, done.flat
        record_harmonisation(result.views, done.offsets, done.shading, done.flat)
        result.harmonisation = {"mode": self.mode, "flat_field": done.flat.to_dict()}
        self.samples = []  # the bake's largest arrays after the fusion: not kept past it
        return done.offsets
