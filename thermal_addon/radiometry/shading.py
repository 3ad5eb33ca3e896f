"""Per-view shading of uncooled thermal cores: an offset that varies across the image, and drifts.

An uncooled core's offset is not flat over the frame: after each shutter correction the lens and
housing warm unevenly, and the frame reads warmer on one side than the other by a degree or so,
differently from shot to shot. On the real DJI survey a quadratic in image position per view,
fitted to the other views, takes a view's mean absolute difference to them from 0.69 to 0.54 C,
and the same field predicted for a view from its neighbours in capture time still takes it to
0.59 C, in flat areas as much as at edges (so it is not geometry).

The model: sample = texel value + offset[view] + shading[view] . basis(x, y), with basis the
terms u, v, u^2, uv, v^2 of the sample's image position (u, v in -1..1 over the frame). A
ramp across the site in world coordinates is one thing the views cannot tell from shading (a
view's own offset and linear terms absorb it); the passes start from no shading and only add
what the views disagree on, and probes ([radiometry] probes) are what pins absolute values.
"""

from __future__ import annotations

import numpy as np

from .offsets import OffsetSolver, fill_offsets, predicted_offset

SHADING_TERMS = ("u", "v", "u^2", "uv", "v^2")
# passes of a fit that starts from a nearby fit (a held-out view's twin from the twin of all views):
# from no shading the passes run to their cap of 8 on the real survey, never under the tolerance
WARM_PASSES = 2


def shading_basis(xy, width: int, height: int) -> np.ndarray:
    """(N, 5) terms of image positions xy (COLMAP pixels: 0..width across the frame)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    u = xy[:, 0] / width * 2.0 - 1.0
    v = xy[:, 1] / height * 2.0 - 1.0
    return np.stack([u, v, u * u, u * v, v * v], axis=1)


def sample_pixels(views, positions, samples) -> list[np.ndarray]:
    """Each view's samples' image positions (COLMAP pixels, the exact camera model of the view)."""
    pixels = []
    for view, (idx, *_rest) in zip(views, samples):
        points = np.asarray(positions)[np.asarray(idx, np.int64)]
        # float32 (a 20th of a pixel at 640 px is 1e-5 of its error): a fine bake holds a hundred million
        pixels.append(view.camera.img_from_cam(view.thermal_from_world.apply(points)).astype(np.float32) if len(points)
                      else np.zeros((0, 2), np.float32))
    return pixels


def sample_bases(views, positions, samples, pixels=None) -> list[np.ndarray]:
    """Each view's basis at its samples' image positions (pixels: sample_pixels', when the caller has them)."""
    pixels = sample_pixels(views, positions, samples) if pixels is None else pixels
    # float32, as the samples' values are (the fits take float64 of what they use)
    return [shading_basis(xy, view.camera.width, view.camera.height).astype(np.float32)
            for view, xy in zip(views, pixels)]


def shaded(samples, bases, shading) -> list:
    """The samples with each view's shading taken off (offsets are left to fuse / view_offsets)."""
    out = []
    for (idx, value, weight, cos), basis, coef in zip(samples, bases, shading):
        if np.all(np.isfinite(coef)) and len(idx):
            value = (np.asarray(value, np.float64) - basis @ coef).astype(np.float32)
        out.append((idx, value, weight, cos))
    return out


def view_shading(samples, bases, positions, passes: int = 8, tolerance: float = 1e-3,
                 min_shared: int = 100, start=None, solver=None) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (V,), shading (V, 5)) of the views against each other; NaN rows for views whose
    offset cannot be estimated (view_offsets). positions: (n_texels, 3), where each sample index
    lies in the world.

    Alternating passes: the offsets of the shaded values (view_offsets), then each view's shading
    as the least-squares fit of its samples' differences to the other views' weighted mean on
    shared texels (one intercept with it; differences beyond 3 robust deviations left out, as
    reflections and occlusion edges are), until no view's shading moves by `tolerance` anywhere
    on its frame or `passes` are done. The passes creep along the one thing the views cannot
    tell (a ramp across the site, traded between the texels and the views' shading: on the real
    survey 0.6 C more ramp for every doubling of the passes), so after each pass that is pinned:
    the shaded twin keeps the quadratic across the site that the unshaded one has (pin_site_quadratic).

    start: (offsets, shading) to begin the passes from instead of no shading, e.g. the fit of these
    views with one more (a held-out view's twin starts from the twin of all views: a view less
    moves the others' estimates a little, and the passes stop once none moves by `tolerance`).
    solver: the OffsetSolver of these samples (or of samples with the same NaNs), when the caller has it."""
    positions = np.asarray(positions, np.float64)
    n_texels = len(positions)
    n_views = len(samples)
    shading = np.zeros((n_views, len(SHADING_TERMS)))
    if start is not None:
        shading = np.nan_to_num(np.asarray(start[1], np.float64).reshape(n_views, len(SHADING_TERMS)))
    sizes = [len(s[0]) for s in samples]
    if n_views == 0 or sum(sizes) == 0:
        return np.full(n_views, np.nan), np.full((n_views, len(SHADING_TERMS)), np.nan)
    idx = np.concatenate([np.asarray(s[0], np.int64) for s in samples])
    weight = np.concatenate([np.asarray(s[2], np.float64) for s in samples])
    values = [np.asarray(s[1], np.float64) for s in samples]
    use = np.where((weight > 0) & np.isfinite(np.concatenate(values)), weight, 0.0)
    sum_w = np.bincount(idx, use, minlength=n_texels)
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    solver = OffsetSolver(samples, n_texels, min_shared) if solver is None else solver
    plain = _consensus(samples, solver.solve(values), n_texels)
    offsets = np.full(n_views, np.nan) if start is None else np.asarray(start[0], np.float64).copy()
    for _ in range(passes):
        offsets = solver.solve([s[1] for s in shaded(samples, bases, shading)], start=offsets)
        level = np.nan_to_num(offsets)
        corrected = np.concatenate([v - b @ c - o for v, b, c, o in zip(values, bases, shading, level)])
        total = np.bincount(idx, use * np.nan_to_num(corrected), minlength=n_texels)
        moved = 0.0
        for k in np.flatnonzero(np.isfinite(offsets)):
            lo, hi = bounds[k], bounds[k + 1]
            own_w = use[lo:hi]
            others_w = sum_w[idx[lo:hi]] - own_w
            with np.errstate(invalid="ignore", divide="ignore"):
                others = (total[idx[lo:hi]] - own_w * np.nan_to_num(corrected[lo:hi])) / others_w
            d = values[k] - level[k] - others  # what view k reads beyond the others and its offset
            ok = np.isfinite(d) & (others_w > 0) & (weight[lo:hi] >= 0.5)
            if ok.sum() < max(min_shared, 4 * len(SHADING_TERMS)):
                continue
            d, basis = d[ok], bases[k][ok]
            centre = np.median(d)
            inside = np.abs(d - centre) <= 3.0 * 1.4826 * max(float(np.median(np.abs(d - centre))), 1e-6)
            design = np.column_stack([np.ones(int(inside.sum())), basis[inside]])
            coef = least_squares(design, d[inside])[1:]
            # the largest change over the frame: every term is at most 1 in magnitude there
            moved = max(moved, float(np.abs(coef - shading[k]).sum()))
            shading[k] = coef
        shading = pin_site_quadratic(samples, bases, shading, solver, positions, plain, offsets)
        if moved < tolerance:
            break
    offsets = solver.solve([s[1] for s in shaded(samples, bases, shading)], start=offsets)
    shading[~np.isfinite(offsets)] = np.nan
    return offsets, shading


def least_squares(design: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The least-squares coefficients of a tall design of a few well-scaled columns (an intercept
    and the shading or site terms, all within -1..1), by the normal equations: the same solution
    as np.linalg.lstsq, whose SVD of the whole (n, 6) design was 30 % of a held-out view's fit on
    the real survey. A rank-deficient design (a view whose samples all lie on a line) falls back
    to lstsq's minimum-norm answer."""
    gram = design.T @ design
    try:
        if np.linalg.cond(gram) < 1e10:
            return np.linalg.solve(gram, design.T @ target)
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(design, target, rcond=None)[0]


def _consensus(samples, offsets, n_texels):
    """The weighted mean of the samples' values less their views' offsets, per texel, and its weight."""
    num, den = np.zeros(n_texels), np.zeros(n_texels)
    for (idx, value, weight, _), offset in zip(samples, np.nan_to_num(offsets)):
        w = np.where((np.asarray(weight) > 0) & np.isfinite(value), weight, 0.0)
        num += np.bincount(idx, w * np.nan_to_num(np.asarray(value, np.float64) - offset), minlength=n_texels)
        den += np.bincount(idx, w, minlength=n_texels)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den, den


def _world_terms(positions, centre, axes, scale):
    """Quadratic terms (no constant) of positions in the site's plane: x, y, x^2, xy, y^2 (scaled)."""
    x, y = (((positions - centre) @ axes[:2].T) / scale).T
    return np.column_stack([x, y, x * x, x * y, y * y])


def pin_site_quadratic(samples, bases, shading, solver, positions, plain=None, start=None) -> np.ndarray:
    """The shading with the field it put into the twin handed back to the views. Each view's
    quadratic in image position can absorb any quadratic across the site (a nadir frame maps
    the ground affinely), so that is what the views cannot tell apart: fit the quadratic over
    the site's plane through (shaded twin - unshaded twin), then add it, as each view sees it
    at its samples, to the view's shading (least squares with an intercept: the offsets take
    the constant). The fit is weighted by the texels' sums of weights: the shading rightly moves
    the texels only one view saw at its frame's border, and those say nothing of the site.
    plain: _consensus of the unshaded samples, when the caller has it; start: offsets near the
    shaded samples' (the solve's starting point)."""
    n_texels = len(positions)
    plain, weight = plain if plain is not None else _consensus(samples, solver.solve([s[1] for s in samples]),
                                                               n_texels)
    with_shading = shaded(samples, bases, shading)
    twin, _ = _consensus(with_shading, solver.solve([s[1] for s in with_shading], start=start), n_texels)
    ok = np.isfinite(plain) & np.isfinite(twin) & (weight > 0)
    if ok.sum() < 6:
        return shading
    centre = positions[ok].mean(axis=0)
    _, _, axes = np.linalg.svd(positions[ok] - centre, full_matrices=False)
    scale = max(float(np.abs((positions[ok] - centre) @ axes[:2].T).max()), 1e-12)
    design = np.column_stack([np.ones(int(ok.sum())), _world_terms(positions[ok], centre, axes, scale)])
    root = np.sqrt(weight[ok])
    field = least_squares(design * root[:, None], (twin - plain)[ok] * root)[1:]
    pinned = shading.copy()
    # the field at every texel once (each view's samples index it): the same rows as at the samples
    at_texel = _world_terms(positions, centre, axes, scale) @ field
    for k, ((idx, *_rest), basis) in enumerate(zip(samples, bases)):
        if len(idx) < len(SHADING_TERMS) + 1 or not np.all(np.isfinite(pinned[k])):
            continue
        at = at_texel[np.asarray(idx, np.int64)]  # where k's samples lie
        pinned[k] += least_squares(np.column_stack([np.ones(len(at)), basis]), at)[1:]
    return pinned


def shading_at(shading, seconds, at_seconds: float) -> np.ndarray:
    """The shading the other views' drift predicts at `at_seconds`: each term as predicted_offset
    predicts an offset (linear in capture time; zeros when no view has one)."""
    shading = np.asarray(shading, np.float64)
    return np.array([predicted_offset(shading[:, j], seconds, at_seconds) for j in range(shading.shape[1])])


def fill_shading(shading, seconds) -> np.ndarray:
    """Every view's shading: a view without an estimate takes the drift at its capture time (each
    term as fill_offsets fills an offset)."""
    shading = np.asarray(shading, np.float64)
    return np.column_stack([fill_offsets("shading", shading[:, j], seconds) for j in range(shading.shape[1])])


def shading_image(coef, width: int, height: int) -> np.ndarray:
    """(height, width) values of one view's shading at its pixel centres (COLMAP: x + 0.5)."""
    ys, xs = np.mgrid[0:height, 0:width]
    xy = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1)
    return (shading_basis(xy, width, height) @ np.asarray(coef, np.float64)).reshape(height, width)
