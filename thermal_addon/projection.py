"""The projection engine: a view's samples without a per-view Cycles bake.

The CameraLight bake lights each texel (its centre, from the POSITION bake) through the thermal
camera model and reads what arrived: for a texel the light reaches inside the frame, the bilinear
blend of the prepared image (R = value * w, G = w, B = 1 where the sensor has data; texels outside
the image count as 0, Blender's CLIP extension) times Cycles' cosine factor; 0 where the light does
not reach. This engine computes the same numbers directly, in float64: the exact camera model
applied to the texel positions, the same blend of the same prepared image, and visibility from
one ray per texel, cast with embree from the camera centre to the texel (the segment Cycles'
shadow ray tests). Decoding (value = R/G, weight = G/B, seen = B > 0) is shared with the bake, so
the cosine factor (1 here) never matters.
"""

from __future__ import annotations

import numpy as np

from .cameras import Camera
from .conventions import Rigid3

SELF_HIT = 1e-4  # a first hit this close to the texel (relative to its distance) is the texel itself
SELF_HIT_M = 1e-5  # ... or this close in reconstruction units


def prepared_from_blender(pixels: np.ndarray, width: int, height: int) -> np.ndarray:
    """A projector's prepared image (Blender RGBA, rows bottom-up) as (H, W, 3) top-down R, G, B."""
    rgba = np.asarray(pixels, np.float32).reshape(height, width, 4)
    return np.ascontiguousarray(rgba[::-1, :, :3])


def blend(prepared: np.ndarray, xy: np.ndarray, lookup: str = "linear") -> np.ndarray:
    """(N, 3) bilinear (or nearest) samples of the prepared image at COLMAP pixel coordinates
    (pixel centres at +0.5), taps outside the image counting as 0 (Blender's CLIP extension)."""
    h, w = prepared.shape[:2]
    x, y = xy[:, 0], xy[:, 1]
    if lookup == "nearest":
        i, j = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
        ok = (i >= 0) & (i < w) & (j >= 0) & (j < h)
        out = np.zeros((len(xy), 3), np.float64)
        out[ok] = prepared[j[ok], i[ok]]
        return out
    fx, fy = x - 0.5, y - 0.5  # continuous index of the pixel grid (centre of pixel k at k)
    i0, j0 = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
    ax, ay = fx - i0, fy - j0
    out = np.zeros((len(xy), 3), np.float64)
    for di, dj, wt in ((0, 0, (1 - ax) * (1 - ay)), (1, 0, ax * (1 - ay)), (0, 1, (1 - ax) * ay), (1, 1, ax * ay)):
        i, j = i0 + di, j0 + dj
        ok = (i >= 0) & (i < w) & (j >= 0) & (j < h)
        out[ok] += wt[ok, None] * prepared[j[ok], i[ok]]
    return out


def project_view(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, normals: np.ndarray,
                 prepared: np.ndarray, first_hit, lookup: str = "linear") -> np.ndarray:
    """(N, 4) what a CameraLight bake of this view writes per texel, up to its cosine factor:
    (R, G, B, 1) of the blend where the camera sees the texel's front inside the frame, else 0.

    first_hit(origins, directions) -> distance to the first surface along each ray (inf: none)."""
    n = len(positions)
    px = np.zeros((n, 4), np.float64)
    px[:, 3] = 1.0
    x_cam = cam_from_world.apply(positions)
    centre = cam_from_world.centre
    to_cam = centre - positions
    facing = np.einsum("ij,ij->i", to_cam, normals) > 0
    cand = np.flatnonzero(facing & (x_cam[:, 2] > 0))
    if cand.size == 0:
        return px
    xy = camera.img_from_cam(x_cam[cand])
    inside = np.all(np.isfinite(xy), axis=1) & (xy[:, 0] >= 0) & (xy[:, 0] <= camera.width) & (
        xy[:, 1] >= 0) & (xy[:, 1] <= camera.height)
    cand, xy = cand[inside], xy[inside]
    rgb = blend(prepared, xy, lookup)
    lit = np.flatnonzero(rgb[:, 2] > 0)
    cand, rgb = cand[lit], rgb[lit]
    if cand.size == 0:
        return px
    dist = np.linalg.norm(to_cam[cand], axis=1)
    hit = first_hit(np.repeat(centre[None], len(cand), 0), -to_cam[cand] / dist[:, None])
    visible = hit >= dist - np.maximum(SELF_HIT * dist, SELF_HIT_M)
    px[cand[visible], :3] = rgb[visible]
    return px
