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
from .sample_subsets import at_texels, subset_fraction, texel_subset
from .shading import WARM_PASSES, fill_shading, sample_bases, sample_pixels, shaded, shading_image, view_shading

READ_TIMES = "read"  # Harmonisation's seconds: read them from the CSV or the images (the CLI's bake)


class Harmonised(NamedTuple):
    fusion: object
    offsets: np.ndarray
    shading: np.ndarray | None  # (V, 5) with harmonise = "shading", else None
    flat: FlatField | None  # None with harmonise = "none" or without the views' radial terms


# the most samples per view the offsets, shading and flat field are fitted from: beyond, a fixed
# subset of whole texels (sample_subsets). Six numbers a view; on the real DJI survey's DSM at
# 1024^2 (184,000 samples a view) validate's held-out error is 0.6987 C from all or from this
# subset, and at 4096^2 (2.9 million a view, 3 % of them fitted) 0.6595 C
FIT_SAMPLES_PER_VIEW = 100_000


class FitSamples(NamedTuple):
    """The samples a harmonisation is fitted from (fit_samples), with their shading bases and
    flat-field terms cut alike (None where the mode has none), and where their texels lie."""
    samples: list
    bases: list | None
    radial: RadialSamples | None
    positions: np.ndarray  # (n, 3): where each of the samples' texel indices lies

    def without(self, k: int) -> FitSamples:
        """The same without view k (a held-out view's fit)."""
        return FitSamples([s for j, s in enumerate(self.samples) if j != k],
                          None if self.bases is None else [b for j, b in enumerate(self.bases) if j != k],
                          None if self.radial is None else self.radial.without(k), self.positions)


def fit_samples(samples, positions, bases=None, radial: RadialSamples | None = None,
                per_view: int = FIT_SAMPLES_PER_VIEW) -> FitSamples:
    """The samples the fit takes: all of them up to per_view a view on average, beyond that a
    fixed subset of whole texels holding about that many (sample_subsets.texel_subset),
    renumbered to the subset's texels (the fit's passes sum over texels: at 4096^2 the whole
    texture's are most of their time)."""
    terms = None if radial is None else radial.terms
    fraction = subset_fraction(samples, per_view * max(len(samples), 1))
    if fraction >= 1.0:
        return FitSamples(samples, bases, radial, np.asarray(positions))
    cut, (cut_bases, cut_terms) = texel_subset(samples, (bases, terms), fraction)
    texels = np.unique(np.concatenate([np.asarray(s[0], np.int64) for s in cut]))
    cut, (cut_bases, cut_terms) = at_texels(cut, (cut_bases, cut_terms), texels, len(positions))
    return FitSamples(cut, cut_bases, None if radial is None else radial.with_terms(cut_terms),
                      np.asarray(positions)[texels])


def harmonise_samples(mode: str, samples, positions, modes, seconds=None, bases=None, start=None, warn=None,
                      radial: RadialSamples | None = None, fit: FitSamples | None = None,
                      texels=None) -> Harmonised:
    """The fusion, offsets, shading and flat field for [thermal] harmonise = mode: each view's
    offset against the others (and with "shading" its shading across the frame, shading.py),
    estimated from the kept samples and removed before the final fusion (a view without an
    estimate: see fill_offsets). seconds: the views' capture seconds (the timed modes; None:
    none known); bases: the shading terms at their samples (shading.sample_bases, for
    "shading"); start: (offsets, shading) to begin the shading's passes from (view_shading);
    warn(message): told of views a timed mode without times cannot estimate; radial: the views'
    flat-field terms (flat_field.sample_radial): the flat field is fitted with the offsets first,
    and where the views show it (FlatField's rule) taken off before the offsets and shading are
    estimated. "none" fuses the samples as they are. positions: (n, 3), where each sample index lies.

    fit: fit_samples of these samples, when the caller has it (validate cuts once for all its
    held-out fits); the estimates come from it, the fusion from every sample. texels: only these
    texels are fused (the fusion's texel k is texels[k]); None: all n."""
    n = len(positions)
    if mode == "none":
        offsets = np.zeros(len(samples))
        fused, _ = _fused_samples(samples, (), texels, n)
        return Harmonised(fuse(fused, offsets, _fusion_size(texels, n), modes), offsets, None, None)
    fit = fit_samples(samples, positions, bases, radial) if fit is None else fit
    # built once: the flat field, the offsets and the shading's passes
    solver = OffsetSolver(fit.samples, len(fit.positions))
    told = fit.samples
    flat = None
    if fit.radial is not None:
        flat = survey_flat_field(told, fit.radial, len(fit.positions), solver)
        if flat.any_estimated:
            told = flat.flattened(told, fit.radial)
    fused, (fused_bases, fused_terms) = _fused_samples(samples, (bases, None if radial is None else radial.terms),
                                                       texels, n)
    if flat is not None and flat.any_estimated:
        fused = flat.flattened(fused, radial.with_terms(fused_terms))
    size = _fusion_size(texels, n)
    if mode != "shading":
        estimated = solver.solve([s[1] for s in told])
        _say_unestimated(mode, estimated, seconds, warn)
        offsets = fill_offsets(mode, estimated, seconds)
        return Harmonised(fuse(fused, offsets, size, modes), offsets, None, flat)
    offsets, shading = (view_shading(told, fit.bases, fit.positions, solver=solver) if start is None else
                        view_shading(told, fit.bases, fit.positions, passes=WARM_PASSES, start=start, solver=solver))
    _say_unestimated(mode, offsets, seconds, warn)
    offsets, shading = fill_offsets(mode, offsets, seconds), fill_shading(shading, seconds)
    return Harmonised(fuse(shaded(fused, fused_bases, shading), offsets, size, modes), offsets, shading, flat)


def _fused_samples(samples, per_view, texels, n: int):
    """The samples (and per-view arrays) the fusion takes: all, or those of `texels` renumbered."""
    if texels is None:
        return samples, tuple(per_view)
    return at_texels(samples, per_view, texels, n)


def _fusion_size(texels, n: int) -> int:
    return n if texels is None else len(texels)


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
