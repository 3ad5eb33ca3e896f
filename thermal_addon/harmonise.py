"""Radiometric harmonisation of views: each view's offset against the consensus of the others.

Uncooled cameras drift between shots; a fused texture inherits the drift as seams and bias. With
every view's fused samples kept (texel indices, values, weights), each view's offset is
estimated against the consensus of all views on the texels they share, iterated with the
corrected values; the offsets' median is held at 0 (the survey's overall level is kept).
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .fusion import Fusion

HARMONISE_MODES = ("none", "offset", "smooth")


def view_offsets(samples, n_texels: int, iterations: int = 30, tolerance: float = 1e-4,
                 min_shared: int = 100) -> np.ndarray:
    """samples: per view (idx, value, weight, cos), as kept_samples makes them. Returns one
    additive offset per view (value units).

    Alternating least squares: the consensus is the per-texel mean of the corrected values, a
    view's offset the median of its differences to it (robust to reflections); the passes repeat
    until no offset changes by more than `tolerance`. (A per-texel median consensus stalls with
    few views per texel: it sits on one of the views' own values.)"""
    # the consensus is the mean fusion's, summed here with bincount over all views' samples at
    # once: a Fusion per pass (its min/max/best-cos accumulators) made this minutes on a real flight
    sizes = [len(s[0]) for s in samples]
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    idx = np.concatenate([np.asarray(s[0], np.int64) for s in samples]) if samples else np.zeros(0, np.int64)
    value = np.concatenate([np.asarray(s[1], np.float64) for s in samples]) if samples else np.zeros(0)
    weight = np.concatenate([np.asarray(s[2], np.float64) for s in samples]) if samples else np.zeros(0)
    view = np.repeat(np.arange(len(samples)), sizes)
    use = weight > 0  # as Fusion.add
    sum_w = np.bincount(idx[use], weight[use], minlength=n_texels)
    robust = np.isfinite(value) & (weight >= 0.5)
    offsets = np.zeros(len(samples))
    for _ in range(iterations):
        corrected = value - offsets[view]
        with np.errstate(invalid="ignore", divide="ignore"):
            consensus = np.bincount(idx[use], weight[use] * corrected[use], minlength=n_texels) / sum_w
        d = corrected - consensus[idx]
        ok = robust & np.isfinite(d)
        step = np.zeros(len(samples))
        for k in range(len(samples)):
            dk = d[bounds[k]:bounds[k + 1]][ok[bounds[k]:bounds[k + 1]]]
            if dk.size >= min_shared:
                step[k] = float(np.median(dk))
        offsets += step
        offsets -= np.median(offsets)
        if np.abs(step).max() < tolerance:
            break
    return offsets


def harmonised(mode: str, views, samples, n: int, modes):
    """(fusion, offsets) for [thermal] harmonise = mode ("offset" or "smooth"): each view's offset
    against the consensus (free, or a drift smooth in capture time) estimated from the kept
    samples and removed before the final fusion."""
    offsets = view_offsets(samples, n)
    if mode == "smooth":
        offsets = smooth_offsets(offsets, capture_times(views))
    return fuse(samples, offsets, n, modes), offsets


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


def capture_times(views) -> np.ndarray:
    """Seconds since the first view, from each thermal image's EXIF capture time."""
    from .pose_hints import read_pose_hints

    stamps = []
    for view in views:
        if view.image_path.suffix.lower() not in (".jpg", ".jpeg"):
            raise InputError("[thermal] harmonise = 'smooth' needs capture times, and this image has no EXIF",
                             view.image_path)
        stamp = read_pose_hints(view.image_path).captured_at
        if not stamp:
            raise InputError("[thermal] harmonise = 'smooth' needs capture times: no DateTimeOriginal here",
                             view.image_path)
        stamps.append(stamp)
    return capture_seconds(stamps)


def _drift(offsets, seconds, degree: int, iterations: int):
    """The robust polynomial in time through the offsets: a function of seconds."""
    offsets = np.asarray(offsets, np.float64)
    t = np.asarray(seconds, np.float64)
    t0, span = t.min(), max(t.max() - t.min(), 1e-9)
    degree = int(min(degree, max(len(np.unique(t)) - 1, 0)))

    def basis(s):
        return np.vander((np.asarray(s, np.float64) - t0) / span * 2 - 1, degree + 1)

    coef, _ = robust_fit(basis(t), offsets, iterations)
    return lambda s: basis(s) @ coef


def smooth_offsets(offsets, seconds, degree: int = 2, iterations: int = 20) -> np.ndarray:
    """A drift smooth in capture time through the free per-view offsets (sensor warm-up): a robust
    (Tukey-weighted) polynomial of `degree` in time, so one view with its own bias (a glint, a
    calibration shutter) does not bend the curve; the result's median is held at 0 as before."""
    fitted = _drift(offsets, seconds, degree, iterations)(seconds)
    return fitted - np.median(fitted)


def predicted_offset(offsets, seconds, at_seconds: float, degree: int = 2, iterations: int = 20) -> float:
    """The offset the drift fitted to these views predicts for a view taken at `at_seconds` (on the
    same level as smooth_offsets: its median over the fitted views is 0). A time outside the fitted
    views' span is held at the nearest end (a polynomial is not extrapolated)."""
    seconds = np.asarray(seconds, np.float64)
    drift = _drift(offsets, seconds, degree, iterations)
    at = float(np.clip(at_seconds, seconds.min(), seconds.max()))
    return float(drift([at])[0] - np.median(drift(seconds)))


def robust_fit(a: np.ndarray, y: np.ndarray, iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Iteratively reweighted least squares with Tukey's biweight: coefficients and the final
    weights. Each pass minimises sum w r^2, so the rows are scaled by sqrt(w) (scaling by w would
    minimise sum w^2 r^2 and over-trust the rows already trusted)."""
    w = np.ones(len(y))
    coef = np.zeros(a.shape[1])
    for _ in range(iterations):
        root = np.sqrt(w)
        coef = np.linalg.lstsq(a * root[:, None], y * root, rcond=None)[0]
        r = y - a @ coef
        scale = 4.685 * 1.4826 * max(np.median(np.abs(r - np.median(r))), 1e-6)
        w_new = np.where(np.abs(r) < scale, (1 - (r / scale) ** 2) ** 2, 0.0)
        if np.allclose(w_new, w, atol=1e-9):
            break
        w = w_new
    return coef, w
