"""Radiometric harmonisation of views: each view's offset against the other views, and the drift.

Uncooled cameras drift between shots; a fused texture inherits the drift as seams and bias. With
every view's fused samples kept (texel indices, values, weights), each view's offset is
estimated against the other views on the texels they share (view_offsets); the offsets' median
is held at 0 (the survey's overall level is kept). Between shots the offset drifts in capture
time (drift_at), which predicts the offset of a view outside the fit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bake.fusion import Fusion
from ..base.compiled import KERNEL_LOCK, compiled_kernels
from ..base.errors import InputError

# The harmonise modes (survey, CLI, Blender enum): label and description of each.
HARMONISE_INFO = {
    "none": ("None", "Each view's values as they are"),
    "offset": ("Offset", "Each view's offset against the other views on the texels they share, removed before "
                         "fusion (and a lens flat field common to the views, where they show one)"),
    "smooth": ("Smooth", "As Offset, and the drift in capture time (EXIF) for a view without an estimate"),
    "shading": ("Shading", "As Smooth, with each view's offset varying across its frame (a quadratic in image "
                           "position)"),
}
HARMONISE_MODES = tuple(HARMONISE_INFO)
TIMED_MODES = ("smooth", "shading")  # the modes that model the drift in capture time


PAIR_CHUNK = 4_000_000  # texel-sharing sample pairs per pass of the normal equations (memory bound)


def view_offsets(samples, n_texels: int, iterations: int = 30, tolerance: float = 1e-3,
                 min_shared: int = 100) -> np.ndarray:
    """samples: per view (idx, value, weight, cos), as kept_samples makes them. Returns one
    additive offset per view (value units); NaN for a view that shares fewer than `min_shared`
    robust samples (weight >= 0.5) with other views (its offset cannot be told: fill_offsets
    says what it gets). The estimated offsets' median is 0, so the survey's overall level is kept.

    A view's offset is the median of its robust samples' differences to the weighted mean of the
    other views' corrected values on the same texels (robust to reflections; the sample's own
    view is left out, or a texel seen by two views would meet it half way and views that see
    much alone would be pulled towards 0). The medians are coupled through the shared texels;
    each pass turns the views' remaining median differences into a joint step through the
    least-squares normal equations of the same samples (one row per view), until no offset moves
    by `tolerance`. (Stepping each view by its own median difference alone converges like
    diffusion along the flight: 30 such passes were not enough on the real survey.)"""
    return OffsetSolver(samples, n_texels, min_shared).solve([s[1] for s in samples], iterations, tolerance)


class OffsetSolver:
    """view_offsets' system for one set of samples (which texels they share, their weights, the
    normal equations), built once and solved for any values of those samples with the same NaNs
    (shading.view_shading solves it once per pass)."""

    def __init__(self, samples, n_texels: int, min_shared: int = 100):
        n_views = self.n_views = len(samples)
        sizes = np.array([len(s[0]) for s in samples], np.int64)
        self.estimated = np.zeros(n_views, bool)
        if n_views == 0 or sizes.sum() == 0:
            return
        idx = np.concatenate([np.asarray(s[0], np.int64) for s in samples])
        value = np.concatenate([np.asarray(s[1], np.float64) for s in samples])
        weight = np.concatenate([np.asarray(s[2], np.float64) for s in samples])
        view = np.repeat(np.arange(n_views), sizes)
        base = np.where((weight > 0) & np.isfinite(value), weight, 0.0)  # as Fusion.add
        shared = (base > 0) & (np.bincount(idx, base > 0, minlength=n_texels)[idx] >= 2)
        robust = shared & (weight >= 0.5)
        self.estimated = np.bincount(view, robust, minlength=n_views) >= min_shared
        keep = np.flatnonzero(shared & self.estimated[view])
        if keep.size == 0:
            self.estimated[:] = False
            return
        self.order = keep[np.argsort(idx[keep], kind="stable")]  # the samples that tell, grouped by texel
        texel = idx[self.order]
        self.view, self.a, self.robust = view[self.order], base[self.order], robust[self.order]
        starts = np.flatnonzero(np.r_[True, texel[1:] != texel[:-1]])
        self.group = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, texel.size]))
        lap = _normal_matrix(self.group, starts, self.view, self.a, n_views)
        self.on = np.flatnonzero(self.estimated)
        self.lap_on = np.linalg.pinv(lap[np.ix_(self.on, self.on)], rcond=1e-9, hermitian=True)  # null space: gauge
        # a view's step, weighted by what its samples say about it (a sample's difference to its
        # texel's mean with itself in is (A - a) / A of its difference to the others'): L's diagonal
        self.diag = np.diag(lap)[self.on]
        self.others_a = np.bincount(self.group, self.a)[self.group] - self.a
        self.by_view = np.argsort(self.view, kind="stable")
        self.robust_by_view = self.robust[self.by_view]
        self.group_start = np.r_[starts, texel.size].astype(np.int64)  # for the compiled pass
        self.position = np.empty(self.by_view.size, np.int64)
        self.position[self.by_view] = np.arange(self.by_view.size)
        self.bounds = np.searchsorted(self.view[self.by_view], self.on)
        self.ends = np.searchsorted(self.view[self.by_view], self.on, side="right")

    def solve(self, values, iterations: int = 30, tolerance: float = 1e-3, start=None) -> np.ndarray:
        """The offsets of these values (one array per view, in the samples' order). start: offsets
        to begin from (a solve of nearby values: each pass of view_shading starts from the last)."""
        if not self.estimated.any():
            return np.full(self.n_views, np.nan)
        value = np.concatenate([np.asarray(v, np.float64) for v in values])[self.order]
        return self.solve_ordered(value, iterations, tolerance, start)

    def solve_ordered(self, value, iterations: int = 30, tolerance: float = 1e-3, start=None) -> np.ndarray:
        """solve for the values of the samples that tell, already in the solver's order (value[i]
        is sample self.order[i]'s: flat_field's passes keep them so)."""
        offsets = np.zeros(self.n_views) if start is None else np.nan_to_num(np.asarray(start, np.float64))
        if not self.estimated.any():
            return np.full(self.n_views, np.nan)
        value = np.asarray(value, np.float64)
        kernels = compiled_kernels()
        for _ in range(iterations):
            step = self._steps(kernels, value, offsets)
            move = self.lap_on @ (self.diag * step)  # the joint step: L move = diag(L) step
            offsets[self.on] += move
            offsets[self.on] -= np.median(offsets[self.on])
            if np.abs(move).max() < tolerance:
                break
        return np.where(self.estimated, offsets, np.nan)


    def _steps(self, kernels, value, offsets) -> np.ndarray:
        """Each estimated view's median difference to the other views (compiled where numba is:
        the same numbers, 10M samples a pass on the real survey at 2048^2)."""
        if kernels is not None:
            d = np.empty(value.size)
            step = np.empty(self.on.size)
            with KERNEL_LOCK:
                kernels.differences_to_others(value, offsets, self.view, self.a, self.group_start, self.others_a,
                                              self.position, d)
                kernels.segment_medians(d, self.robust_by_view, self.bounds, self.ends, step)
            return step
        corrected = value - offsets[self.view]
        with np.errstate(invalid="ignore", divide="ignore"):
            others = (np.bincount(self.group, self.a * corrected)[self.group] - self.a * corrected) / self.others_a
        d = (corrected - others)[self.by_view]
        use = self.robust_by_view & np.isfinite(d)
        return np.array([np.median(d[lo:hi][use[lo:hi]]) for lo, hi in zip(self.bounds, self.ends)])


def _normal_matrix(group, starts, view, a, n_views):
    """L of the least-squares normal equations of sum a (value - offset[view] - texel value)^2
    with the texel values eliminated: diag(sum a) - sum over texels of a a^T / A (A: the texel's
    sum of a). Summed over the sample pairs of whole texels, PAIR_CHUNK pairs at a time."""
    total = np.bincount(group, a)
    with np.errstate(invalid="ignore", divide="ignore"):
        scaled = np.where(total[group] > 0, a / total[group], 0.0)
    kernels = compiled_kernels()
    if kernels is not None:  # the same pairs in one compiled pass (10M samples: 4 s of numpy)
        m = np.zeros((n_views, n_views))
        with KERNEL_LOCK:
            kernels.normal_pairs(np.r_[starts, view.size].astype(np.int64), view, a, scaled, m)
        return np.diag(np.bincount(view, a, minlength=n_views)) - m
    m = np.zeros(n_views * n_views)
    count = np.diff(np.r_[starts, view.size])
    per_sample = count[group]  # the texel's samples each sample pairs with (itself included)
    ends = np.cumsum(per_sample)
    lo = 0
    while lo < view.size:
        hi = int(np.searchsorted(ends, ends[lo] - per_sample[lo] + PAIR_CHUNK, side="right"))
        hi = max(hi, lo + 1)
        hi = int(starts[np.searchsorted(starts, hi, side="left")]) if hi < view.size else view.size
        rep = per_sample[lo:hi]
        first = np.repeat(np.arange(lo, hi), rep)
        within = np.arange(first.size) - np.repeat(np.cumsum(rep) - rep, rep)
        second = np.repeat(starts[group[lo:hi]], rep) + within
        m += np.bincount(view[first] * n_views + view[second], a[first] * scaled[second],
                         minlength=n_views * n_views)
        lo = hi
    return np.diag(np.bincount(view, a, minlength=n_views)) - m.reshape(n_views, n_views)


def fill_offsets(mode: str, offsets, seconds=None) -> np.ndarray:
    """The offsets a bake removes, from view_offsets' (NaN: not estimated). "offset": such a view
    keeps the survey's level (0); "smooth" or "shading": it takes the drift at its capture time
    (drift_at), or without capture times (seconds None) the survey's level too. A view in the
    bake that shares enough with the others is estimated either way: times only predict."""
    offsets = np.asarray(offsets, np.float64)
    missing = ~np.isfinite(offsets)
    if not missing.any():
        return offsets
    if mode in TIMED_MODES and seconds is not None and not missing.all():
        seconds = np.asarray(seconds, np.float64)
        return np.where(missing, drift_at(offsets[~missing], seconds[~missing], seconds), offsets)
    return np.where(missing, 0.0, offsets)


def kept_samples(idx, value, weight, cos):
    """One view's decoded samples as harmonisation and validation keep them (compact dtypes)."""
    return (np.asarray(idx, np.int32), np.asarray(value, np.float32), np.asarray(weight, np.float32),
            np.asarray(cos, np.float32))


def fuse(samples, offsets, n_texels: int, modes) -> Fusion:
    """Fusion of the kept samples with each view's offset removed (incidence cosines kept, so
    the weighted mode is the bake's own)."""
    fusion = Fusion(n_texels, modes)
    for (idx, value, weight, cos), offset in zip(samples, offsets):
        fusion.add(idx, value - offset, weight, cos)
    return fusion


def capture_seconds(stamps) -> np.ndarray:
    """Seconds since the first of EXIF-style "YYYY:MM:DD HH:MM:SS" stamps (dashes accepted)."""
    from datetime import datetime

    times = []
    for s in stamps:
        text = str(s).strip().replace("-", ":")
        times.append(datetime.strptime(text[:19], "%Y:%m:%d %H:%M:%S").timestamp())
    t = np.asarray(times, np.float64)
    return t - t.min()


def read_capture_csv(path: Path) -> dict[str, float]:
    """{image name: seconds} of a capture-time CSV: one row per thermal image, its name (the file
    name or its stem) then its capture time in seconds (any origin: only differences count); a
    header row, `;` or tab separators and a UTF-8 BOM (Excel's) are read. The same table that
    [[sequence]] timestamps takes per frame, here per image of a survey whose files carry no
    EXIF (TIFF, PNG, EXR, NPY)."""
    import csv

    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the capture times ({exc})", path) from None
    try:
        dialect = csv.Sniffer().sniff(text[:4096], delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    table: dict[str, float] = {}
    for line, row in enumerate(csv.reader(text.splitlines(), dialect), start=1):
        cells = [c.strip() for c in row]
        if not any(cells):
            continue
        if len(cells) < 2 or not cells[0]:
            raise InputError(f"line {line}: a row is an image's name then its capture time in seconds, got "
                             f"{row!r}", path)
        try:
            seconds = float(cells[1])
        except ValueError:
            if not table and line == 1:
                continue  # a header
            raise InputError(f"line {line}: the capture time of {cells[0]!r} must be a number of seconds, got "
                             f"{cells[1]!r}", path) from None
        if not np.isfinite(seconds):
            raise InputError(f"line {line}: the capture time of {cells[0]!r} must be finite, got {cells[1]!r}", path)
        for key in dict.fromkeys((cells[0], Path(cells[0]).stem)):
            if key in table:
                raise InputError(f"line {line}: {cells[0]!r} is in the file twice", path)
            table[key] = seconds
    if not table:
        raise InputError("no capture time in the file (rows: image name, seconds)", path)
    return table


def capture_times(views, mode: str = "smooth", times_csv: Path | None = None) -> np.ndarray:
    """Seconds since the first view, from times_csv ([thermal] capture_times) when given, else
    from each thermal image's EXIF capture time (mode: the harmonise mode that needs them, for
    the message)."""
    if times_csv is not None:
        table = read_capture_csv(times_csv)
        missing = [v.image_path.name for v in views if v.name not in table and v.image_path.name not in table]
        if missing:
            names = ", ".join(missing[:5]) + (f", ... ({len(missing) - 5} more)" if len(missing) > 5 else "")
            raise InputError(f"[thermal] capture_times has no row for {len(missing)} of the {len(views)} thermal "
                             f"images: {names}", times_csv)
        t = np.array([table.get(v.name, table.get(v.image_path.name)) for v in views], np.float64)
        return t - t.min() if len(t) else t
    from ..io.pose_hints import read_pose_hints

    stamps = []
    for view in views:
        if view.image_path.suffix.lower() not in (".jpg", ".jpeg"):
            raise InputError(f"[thermal] harmonise = '{mode}' needs capture times, and this image has no EXIF "
                             "([thermal] capture_times takes them from a CSV)", view.image_path)
        stamp = read_pose_hints(view.image_path).captured_at
        if not stamp:
            raise InputError(f"[thermal] harmonise = '{mode}' needs capture times: no DateTimeOriginal here",
                             view.image_path)
        stamps.append(stamp)
    return capture_seconds(stamps)


def known_capture_times(views, mode: str, times_csv: Path | None = None) -> np.ndarray | None:
    """capture_times, or None when the images carry none and no CSV gives them: a bake estimates
    every view it holds without them (an unreadable or incomplete CSV is still an error)."""
    if times_csv is None and untimed_images(views):
        return None
    return capture_times(views, mode, times_csv)


def check_times_csv(views, mode: str, times_csv: Path | None) -> None:
    """A capture-times CSV that cannot give every view's time is an error before any view is baked."""
    if mode in TIMED_MODES and times_csv is not None:
        capture_times(views, mode, times_csv)


def untimed_images(views) -> list:
    """The views' thermal images that carry no capture time (no EXIF, or no DateTimeOriginal in it)."""
    from ..io.pose_hints import read_pose_hints

    return [v.image_path for v in views if v.image_path.suffix.lower() not in (".jpg", ".jpeg")
            or not read_pose_hints(v.image_path).captured_at]


def require_capture_times(views, mode: str, survey_path=None, times_csv: Path | None = None):
    """Predicting a view the bake does not hold (thermal validate's held-out views) with
    harmonise = "smooth"/"shading" takes the drift at its capture time: refused up front, before
    any view is baked, when an image has no capture time (naming them) or the CSV is wrong."""
    if mode not in TIMED_MODES:
        return
    if times_csv is not None:
        capture_times(views, mode, times_csv)
        return
    missing = untimed_images(views)
    if missing:
        raise InputError(untimed_message(views, mode, missing) + " (a held-out view's offset is predicted from its "
                         "capture time)", survey_path)


def untimed_message(views, mode: str, missing) -> str:
    names = ", ".join(p.name for p in missing[:5]) + (f", ... ({len(missing) - 5} more)" if len(missing) > 5 else "")
    return (f"[thermal] harmonise = '{mode}' needs each thermal image's capture time (EXIF DateTimeOriginal, or "
            f"[thermal] capture_times = a CSV of name, seconds), and {len(missing)} of {len(views)} have none: "
            f"{names} in {missing[0].parent}")


def drift_at(offsets, seconds, at_seconds) -> np.ndarray:
    """The sensor's drift at `at_seconds`, from views' offsets at their capture times: linear in time
    between the shots before and after, held at the first and last shot outside them (not
    extrapolated); shots taken in the same second count as their mean offset.

    Why piecewise linear and not a curve through the whole flight: an uncooled core drifts
    steadily between its shutter (flat-field) corrections and jumps at each one. On the real DJI
    survey the views' offsets fall by 3.4 C over 24 s and jump back by 3 C in one shot; leaving
    each view out in turn, its neighbours predict its offset to 0.29 C (mean absolute), a robust
    quadratic in time through all the others to 0.83 C."""
    t, inverse = np.unique(np.asarray(seconds, np.float64), return_inverse=True)
    level = np.bincount(inverse, np.asarray(offsets, np.float64)) / np.bincount(inverse)
    return np.interp(np.asarray(at_seconds, np.float64), t, level)


def predicted_offset(offsets, seconds, at_seconds: float) -> float:
    """The offset the drift of these views (view_offsets', NaN where not estimated) predicts for a
    view taken at `at_seconds`, on their level."""
    offsets = np.asarray(offsets, np.float64)
    seconds = np.asarray(seconds, np.float64)
    known = np.isfinite(offsets)
    if not known.any():
        return 0.0
    return float(drift_at(offsets[known], seconds[known], at_seconds))
