"""Held-out views: how well a twin predicts a thermal image it was not made from.

For each held-out view the twin is fused from every other view's samples (the bake's own, kept
once: no view is baked twice), rendered into the held-out view with its exact camera model (a
ray per pixel into the mesh, the texel under the hit) and compared with that view's own values
over the pixels both cover. The numbers per view and pooled: mean and median absolute error,
RMSE, signed mean offset (twin minus view), and the same with the offset predicted for the view
(harmonise = "smooth": the drift in capture time fitted to the other views) and with the view's
own median offset removed (what is left is geometry and resampling, not the sensor's drift).
"""

from __future__ import annotations

import numpy as np

from ..base.errors import InputError

DEFAULT_HOLDOUT = 8
RESIDUAL_LIMIT_C = 5.0  # residual pictures run from -5 (blue) through 0 (white) to +5 (red) units
NO_DATA_GREY = 96  # residual pictures: pixels the twin or the view does not cover


def residual_file(view_name: str) -> str:
    """The residual picture of a held-out view in the validate folder."""
    return f"residual_{view_name}.png"


def holdout_indices(n_views: int, count: int) -> list[int]:
    """`count` views spread evenly over the flight (its order), never all of them."""
    if count < 1:
        raise InputError(f"--holdout must be at least 1, got {count}")
    if count >= n_views:
        raise InputError(f"--holdout {count}: the survey has {n_views} views, and a held-out view needs others "
                         "to make the twin from")
    return sorted({int(round(x)) for x in np.linspace(0, n_views - 1, count)})


def chosen_views(names: list[str], holdout: int | None, views: str | None) -> list[int]:
    """Indices of the held-out views: --views NAME,NAME,... (names or 0-based indices) or --holdout N."""
    if views:
        picked = []
        for item in (s.strip() for s in views.split(",") if s.strip()):
            if item.isdigit() and int(item) < len(names):
                picked.append(int(item))
            elif item in names:
                picked.append(names.index(item))
            else:
                raise InputError(f"--views: no view {item!r} in the survey (views are named like {names[0]!r})")
        if len(set(picked)) >= len(names):
            raise InputError("--views holds out every view: keep some to make the twin from")
        return sorted(set(picked))
    return holdout_indices(len(names), DEFAULT_HOLDOUT if holdout is None else holdout)


def texels_in_view(covered: np.ndarray, resolution: int, tri_uv: np.ndarray, hit_tri, hit_bary) -> np.ndarray:
    """Per hit, the twin's texel under it (an index into the covered texels; -1 where the hit's
    texel is not on the UV charts). covered: the covered texels' flat indices, sorted (Blender
    row order, row 0 at v = 0); tri_uv: (m, 3, 2) UVs of each triangle's corners; hit_*: the
    hits' triangles and barycentric coordinates (the texel is the one the UV falls in, as Blender
    reads an image with closest interpolation)."""
    uv = np.einsum("ij,ijk->ik", hit_bary, tri_uv[hit_tri])
    col = np.clip(np.floor(uv[:, 0] * resolution).astype(np.int64), 0, resolution - 1)
    row = np.clip(np.floor(uv[:, 1] * resolution).astype(np.int64), 0, resolution - 1)
    flat = row * resolution + col
    covered = np.asarray(covered, np.int64)
    if not len(covered):
        return np.full(len(flat), -1, np.int64)
    at = np.minimum(np.searchsorted(covered, flat), len(covered) - 1)
    return np.where(covered[at] == flat, at, -1)


def residual_summary(residual: np.ndarray) -> dict:
    """Error figures of twin - view over the finite pixels (units of the values)."""
    d = np.asarray(residual, np.float64)
    d = d[np.isfinite(d)]
    if not d.size:
        return {"pixels": 0}
    a = np.abs(d)
    return {"pixels": int(d.size), "mean_abs": float(a.mean()), "median_abs": float(np.median(a)),
            "rmse": float(np.sqrt(np.mean(d * d))), "offset": float(d.mean()), "p95_abs": float(np.percentile(a, 95))}


def residual_picture(residual: np.ndarray, limit: float = RESIDUAL_LIMIT_C) -> np.ndarray:
    """(H, W, 3) uint8 BGR: blue below zero, white at zero, red above, saturating at +-limit; grey
    where there is no residual. (A plain two-sided ramp: the project's colour maps are one-sided.)"""
    r = np.asarray(residual, np.float64)
    t = np.clip(np.nan_to_num(r / limit, nan=0.0), -1.0, 1.0)
    fade = (255 * (1.0 - np.abs(t))).astype(np.uint8)
    img = np.empty(r.shape + (3,), np.uint8)
    img[..., 0] = np.where(t < 0, 255, fade)  # blue channel (BGR)
    img[..., 1] = fade
    img[..., 2] = np.where(t > 0, 255, fade)
    img[~np.isfinite(r)] = NO_DATA_GREY
    return img
