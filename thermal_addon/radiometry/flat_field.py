"""A lens flat field common to the views: a radial fall-off in the image, one per camera, estimated
with the views' offsets from the texels they share, and kept only when the views show it.

The model: sample = texel value + offset[view] + a r^2 + b r^4, with r the distance from the
image centre over the half-diagonal (0 at the centre, 1 at a corner), so the field is 0 at the
centre (the offsets take any constant) and a + b at the corners. A vignetting or a housing's
flat-field error is the same in every shot of a camera; an uncooled core's shading differs from
shot to shot (shading.py). Which of the two a survey shows is decided from the data
(CameraField.estimated): the corner fall-off must stand out of the spread of what each view shows
of it by SELECT_T standard errors (the views are the sample: a field that is the shots' own
varies from shot to shot, so its mean over the views has a large standard error however many
texels each view holds), and must take at least MIN_GAIN of the shared samples' mean absolute
difference to the other views (a field that explains next to nothing is not worth a term).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .sample_subsets import subset_fraction, texel_subset

FLAT_TERMS = ("r^2", "r^4")
SELECT_T = 3.0  # the corner fall-off against its standard error across the views
MIN_GAIN = 0.01  # the least fraction of the shared samples' mean absolute difference it must explain
PASSES = 12  # joint steps of the offsets and the field; they stop once the corner moves < TOLERANCE
TOLERANCE = 1e-4  # and no offset by more than OFFSET_TOLERANCE (value units)
OFFSET_TOLERANCE = 1e-3


def radial_terms(xy, width: int, height: int) -> np.ndarray:
    """(N, 2) terms r^2, r^4 of image positions xy (COLMAP pixels: 0..width across the frame)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    r2 = ((xy[:, 0] - width / 2.0) ** 2 + (xy[:, 1] - height / 2.0) ** 2) / ((width / 2.0) ** 2 + (height / 2.0) ** 2)
    return np.stack([r2, r2 * r2], axis=1)


def flat_image(coef, width: int, height: int) -> np.ndarray:
    """(height, width) values of a flat field at the pixel centres (COLMAP: x + 0.5)."""
    ys, xs = np.mgrid[0:height, 0:width]
    xy = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1)
    return (radial_terms(xy, width, height) @ np.asarray(coef, np.float64)).reshape(height, width)


@dataclass
class RadialSamples:
    """Each view's flat-field terms at its samples and the camera it belongs to (an index into
    cameras: the views of one camera share one field)."""

    terms: list  # (n_k, 2) per view
    camera: np.ndarray  # (V,) int
    cameras: list  # a label per camera

    def with_terms(self, terms: list) -> RadialSamples:
        """The same views and cameras with other terms (of a subset of each view's samples)."""
        return RadialSamples(terms, self.camera, self.cameras)

    def without(self, k: int) -> RadialSamples:
        """The same without view k (a held-out view's fit)."""
        return RadialSamples([t for j, t in enumerate(self.terms) if j != k], np.delete(self.camera, k), self.cameras)


def sample_radial(views, pixels) -> RadialSamples:
    """RadialSamples of views from their samples' image positions (shading.sample_pixels)."""
    labels, camera = [], []
    for view in views:
        c = view.camera
        if c not in labels:
            labels.append(c)
        camera.append(labels.index(c))
    terms = [radial_terms(xy, v.camera.width, v.camera.height).astype(np.float32) for v, xy in zip(views, pixels)]
    names = [f"{c.model} {c.width}x{c.height}" for c in labels]
    names = [n if names.count(n) == 1 else f"{n} #{g + 1}" for g, n in enumerate(names)]  # two of one kind
    return RadialSamples(terms, np.asarray(camera, np.int64), names)


@dataclass
class CameraField:
    """One camera's fitted field and the decision. corner: a + b, the fall-off at a corner;
    standard_error: of the corner across the camera's views (each view's own amplitude of the
    field, times the corner); gain: the fraction of the shared samples' mean absolute difference
    to the other views the field takes off."""

    camera: str
    views: int
    coefficients: tuple = (0.0, 0.0)
    corner: float = 0.0
    standard_error: float = float("nan")
    shown: float = 0.0  # the mean over the views of the corner each shows
    gain: float = 0.0
    estimated: bool = False
    reason: str = ""

    def to_dict(self) -> dict:
        return {"camera": self.camera, "views": self.views, "estimated": self.estimated,
                "coefficients": [float(c) for c in self.coefficients], "corner": float(self.corner),
                "standard_error": float(self.standard_error) if np.isfinite(self.standard_error) else None,
                "views_mean_corner": float(self.shown),
                "gain": float(self.gain), "reason": self.reason}


@dataclass
class FlatField:
    """The survey's flat field: a CameraField per camera, the camera of each view (an index into
    cameras) and each view's amplitude of its camera's field (what the rule weighs)."""

    cameras: list = field(default_factory=list)
    camera: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per view: the share of the field it shows

    def view_corners(self) -> np.ndarray:
        """The corner each view shows (its amplitude times its camera's fitted corner; NaN: cannot tell)."""
        return np.array([a * self.cameras[int(g)].corner for a, g in zip(self.amplitude, self.camera)])

    def coefficients(self, k: int) -> np.ndarray:
        """The field view k has taken off (zeros where it was left out)."""
        if not self.cameras or k >= len(self.camera):
            return np.zeros(len(FLAT_TERMS))
        c = self.cameras[int(self.camera[k])]
        return np.asarray(c.coefficients, np.float64) if c.estimated else np.zeros(len(FLAT_TERMS))

    @property
    def any_estimated(self) -> bool:
        return any(c.estimated for c in self.cameras)

    def flattened(self, samples, radial: RadialSamples) -> list:
        """The samples with their camera's field taken off (where estimated)."""
        out = []
        for k, ((idx, value, weight, cos), terms) in enumerate(zip(samples, radial.terms)):
            coef = self.coefficients(k)
            if np.any(coef) and len(idx):
                value = (np.asarray(value, np.float64) - terms @ coef).astype(np.float32)
            out.append((idx, value, weight, cos))
        return out

    def to_dict(self) -> dict:
        """report.json's "flat_field"."""
        return {"terms": list(FLAT_TERMS), "radius": "distance from the image centre over the half-diagonal "
                "(1 at a corner)", "corner": "a + b, the field at a corner (value units; negative: the corners "
                "read colder)", "rule": f"estimated when the corner stands {SELECT_T:g} standard errors (across "
                f"the views) out of 0 and takes {MIN_GAIN:.0%} or more off the shared samples' mean absolute "
                "difference to the other views", "cameras": [c.to_dict() for c in self.cameras]}


def flat_field_line(summary: dict) -> str:
    """The CLI's line for report.json's "flat_field" ("" when there is none)."""
    parts = []
    for c in (summary or {}).get("cameras", []):
        a, b = c["coefficients"]
        se = "?" if c["standard_error"] is None else f"{c['standard_error']:.3f}"  # None: fewer than 3 views tell
        fit = f"corner {c['corner']:+.3f} +- {se} (a {a:+.3f}, b {b:+.3f})"
        if c["estimated"]:
            parts.append(f"{c['camera']}: estimated, {fit}, {c['gain']:.0%} off the views' differences")
        else:
            parts.append(f"{c['camera']}: left out, {fit}: {c['reason']}")
    return "flat field " + "; ".join(parts) if parts else ""


FIT_SAMPLES = 1_000_000  # the most samples the field is fitted from (a subset of whole texels beyond)


def survey_flat_field(samples, radial: RadialSamples, n_texels: int, solver=None,
                      max_samples: int = FIT_SAMPLES) -> FlatField:
    """fit_flat_field of the survey's samples, or beyond max_samples of a fixed subset of whole
    texels that holds about that many (sample_subsets: the same texels every run).
    Two terms per camera are told as well by a million samples as by all of them (the standard
    error is the views' spread, not the samples'), and the fit's time is the samples'. solver:
    the OffsetSolver of all the samples, used when they are not cut."""
    from .offsets import OffsetSolver

    fraction = subset_fraction(samples, max_samples)
    if fraction >= 1.0:
        return fit_flat_field(samples, radial, solver if solver is not None else OffsetSolver(samples, n_texels))
    subset, (terms,) = texel_subset(samples, (radial.terms,), fraction)
    return fit_flat_field(subset, radial.with_terms(terms),
                          OffsetSolver(subset, n_texels))


def fit_flat_field(samples, radial: RadialSamples, solver) -> FlatField:
    """The flat field of each camera, fitted jointly with the views' offsets against each other on
    the texels they share (solver: offsets.OffsetSolver of these samples), and the decision.

    From the robust offsets of the samples as they are (the solver's), each pass is one joint
    least-squares step for the offsets and every camera's a, b (the texel values eliminated, as
    the solver's normal equations do), of the residuals clipped at 3 robust deviations (as
    reflections and occlusion edges are: Huber's estimate, by steps). The joint step is what
    makes it converge in a few passes: the offsets absorb each view's mean of the field, and an
    alternation of offsets and field would creep. (Solving the robust offsets again before every
    step gave nearly the same field on the real survey at 1024^2, corner -0.863 against -0.879 C,
    in 13 s instead of 9.)

    Then each view's own amplitude of the fitted field (its samples' difference to the other
    views, the others corrected, against the field at its own samples): the corner's standard
    error is that amplitude's spread over the camera's views."""
    n_cam = len(radial.cameras)
    cameras = [CameraField(radial.cameras[g], int(np.sum(radial.camera == g))) for g in range(n_cam)]
    result = FlatField(cameras, radial.camera.copy())
    if not solver.estimated.any():
        for c in cameras:
            c.reason = "no view shares enough with the others"
        return result
    values = np.concatenate([np.asarray(s[1], np.float64) for s in samples])[solver.order]
    terms = np.concatenate([np.asarray(t, np.float64).reshape(-1, 2) for t in radial.terms])[solver.order]
    cam = radial.camera[solver.view]
    n_cols = 2 * n_cam
    design = np.zeros((len(values), n_cols))
    for g in range(n_cam):
        on = cam == g
        design[on, 2 * g:2 * g + 2] = terms[on]
    a, group, view, n_views = solver.a, solver.group, solver.view, solver.n_views
    total_a = np.bincount(group, a)

    def centred(x):  # x less its texel's weighted mean (itself in): the texel value eliminated
        if x.ndim == 1:
            return x - np.bincount(group, a * x)[group] / total_a[group]
        return np.column_stack([centred(x[:, j]) for j in range(x.shape[1])])

    p_design = centred(design)
    weighted = design * a[:, None]
    # C: views x field columns; M: field columns x field columns (the joint normal equations' blocks)
    c_block = np.stack([np.bincount(view, a * p_design[:, j], minlength=n_views) for j in range(n_cols)], axis=1)
    on = solver.on
    c_on = c_block[on]
    schur = weighted.T @ p_design - c_on.T @ solver.lap_on @ c_on
    coef = np.zeros(n_cols)
    offsets = np.nan_to_num(solver.solve_ordered(values))  # the robust offsets of the field-free samples
    baseline = None
    for _ in range(PASSES):
        r = centred(values - design @ coef - offsets[view])
        if baseline is None:
            baseline = _robust_abs(r, solver.robust)
        psi = _clipped(r, solver.robust)
        b_o = np.bincount(view, a * psi, minlength=n_views)[on]
        step = np.linalg.lstsq(schur, weighted.T @ psi - c_on.T @ solver.lap_on @ b_o, rcond=1e-10)[0]
        move = solver.lap_on @ (b_o - c_on @ step)  # the offsets' part of the same joint step
        coef += step
        offsets[on] += move
        offsets[on] -= np.median(offsets[on])  # the survey's level, as the solver keeps it
        if np.abs(step[0::2] + step[1::2]).max() < TOLERANCE and np.abs(move).max() < OFFSET_TOLERANCE:
            break
    residual = centred(values - design @ coef - offsets[view])
    fitted = _robust_abs(residual, solver.robust)
    amplitude = result.amplitude = _view_amplitudes(values - offsets[view], design @ coef, solver)
    for g, c in enumerate(cameras):
        c.coefficients = (float(coef[2 * g]), float(coef[2 * g + 1]))
        c.corner = c.coefficients[0] + c.coefficients[1]
        own = amplitude[(radial.camera == g) & np.isfinite(amplitude)]
        if own.size >= 3:  # the corner each view shows is its amplitude times the fitted one
            c.standard_error = float(abs(c.corner) * np.std(own, ddof=1) / np.sqrt(own.size))
            c.shown = float(c.corner * np.mean(own))
        c.gain = float(_camera_gain(baseline, fitted, solver, cam, g))
        c.estimated, c.reason = _decide(c, own.size)
    return result


def _decide(c: CameraField, n_views: int) -> tuple[bool, str]:
    if n_views < 3:
        return False, f"{n_views} of its views share enough with the others: too few to tell a lens from a shot"
    if not np.isfinite(c.standard_error) or abs(c.shown) < SELECT_T * c.standard_error:
        return False, (f"the corner is within {SELECT_T:g} standard errors of 0 across the views: the shots' own, "
                       "not the lens's")
    if c.gain < MIN_GAIN:
        return False, f"it explains {c.gain:.1%} of the views' differences (less than {MIN_GAIN:.0%})"
    return True, ""


def _clipped(r, robust):
    """r clipped at 3 robust deviations of the robust samples' r (a Huber step)."""
    scale = 1.4826 * float(np.median(np.abs(r[robust]))) if robust.any() else 0.0
    limit = 3.0 * max(scale, 1e-9)
    return np.clip(r, -limit, limit)


def _robust_abs(r, robust):
    """|r| of the robust samples."""
    return np.abs(r[robust])


def _camera_gain(baseline, fitted, solver, cam, g) -> float:
    """The fraction of camera g's robust samples' mean absolute (texel-centred) difference the field takes off."""
    mine = cam[solver.robust] == g
    before = float(np.mean(baseline[mine])) if mine.any() else 0.0
    after = float(np.mean(fitted[mine])) if mine.any() else 0.0
    return 1.0 - after / before if before > 0 else 0.0


def _view_amplitudes(corrected, field_values, solver) -> np.ndarray:
    """Each view's amplitude of the fitted field: its samples' difference to the other views' mean
    (the others' field and offsets taken off) regressed on the field at its own samples, with an
    intercept; 1 where the view shows the whole field, 0 where it shows none; NaN where it cannot
    tell (too few robust samples, or the field flat over them)."""
    a, group = solver.a, solver.group
    flat = corrected - field_values  # every sample with its field off
    others = (np.bincount(group, a * flat)[group] - a * flat) / solver.others_a
    d = corrected - others  # the view's own field still in
    out = np.full(solver.n_views, np.nan)
    for k, lo, hi in zip(solver.on, solver.bounds, solver.ends):
        mine = solver.by_view[lo:hi]  # view k's samples
        mine = mine[solver.robust[mine] & np.isfinite(d[mine])]
        if mine.size < 20:
            continue
        x, y = field_values[mine], d[mine]
        if np.ptp(x) <= 1e-12:
            continue
        centre = np.median(y - x)
        inside = np.abs(y - x - centre) <= 3.0 * 1.4826 * max(float(np.median(np.abs(y - x - centre))), 1e-9)
        x, y = x[inside], y[inside]
        xc = x - x.mean()
        den = float(xc @ xc)
        if den <= 1e-12:
            continue
        out[k] = float(xc @ (y - y.mean()) / den)
    return out
