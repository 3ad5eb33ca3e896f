"""The projection engine: a view's samples without a per-view Cycles bake.

The CameraLight bake lights each texel (its centre, from the POSITION bake) through the thermal
camera model and reads what arrived: for a texel the light reaches inside the frame, the bilinear
blend of the prepared image (R = value * w, G = w, B = 1 where the sensor has data; texels outside
the image count as 0, Blender's CLIP extension) times Cycles' cosine factor; 0 where the light does
not reach. This engine computes the same numbers directly: the exact camera model applied to the
texel positions (float64: COLMAP's formulas inside the compiled loop for the perspective and
fisheye families, pycolmap's compiled model for the others and in the numpy passes), the same blend
of the same prepared image (float32 like Blender's image in the numpy passes, float64 in the
compiled loops), and visibility from the view's depth map (cast once per view: the scene build's,
made for the edge weights, when the bake's occluders are the same triangles): a texel is seen
when it is no farther than the surface the depth map interpolates at its pixel; where the four
pixels around it are not one smooth surface (a depth jump: an occlusion edge), one ray per texel
is cast with embree from the camera centre to the texel, the segment Cycles' shadow ray tests.
Decoding (value = R/G, weight = G/B, seen = B > 0) is shared with the bake, so the cosine factor
(1 here) never matters.

The per-texel loops run compiled (kernels.py, numba) where numba imports, else as numpy
passes over blocks of texels; both give the same texels and values (tests/test_projection_kernels.py).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..base.compiled import KERNEL_LOCK, compiled_kernels
from ..base.conventions import Rigid3
from ..camera.models import Camera

SELF_HIT = 1e-4  # a first hit this close to the texel (relative to its distance) is the texel itself
SELF_HIT_M = 1e-5  # ... or this close in reconstruction units
DEPTH_TOLERANCE = 1e-3  # a texel this much (relative) behind the interpolated depth still counts as on it
SMOOTH_JUMP = 0.03  # four depths within 3 % of each other are one smooth surface (edge_weights.DEPTH_JUMP)
HIDDEN = 0.03  # a texel this much (relative) behind the interpolated surface is hidden by it; between
# DEPTH_TOLERANCE and HIDDEN (a crease: the four pixels see two faces of one corner) it gets an exact ray
MIN_WEIGHT = 1e-4  # G below this: the sample sits on an edge or the border (weight 0)
GATHER_THREADS = max(1, min(4, os.cpu_count() or 1))  # frames gathered in parallel (TexelTaps.apply)
PROJECT_THREADS = GATHER_THREADS  # blocks of texels projected in parallel (project_rows)


@dataclass
class ViewRecord:
    name: str
    seen_texels: int = 0
    used_texels: int = 0
    rejected: dict = field(default_factory=dict)
    seconds: float = 0.0
    chunks_baked: int = 1
    offset: float = 0.0  # radiometric harmonisation: removed from this view's values before fusion
    shading: list = field(default_factory=list)  # harmonise = "shading": its terms' coefficients (shading.py)
    flat_field: list = field(default_factory=list)  # its camera's flat field a, b taken off, if kept (flat_field.py)
    cached: bool = False  # taken from the view cache instead of baked
    engine: str = "cameralight"  # cameralight (Cycles) or projection (projection.py)


def decode_samples(view, px, positions, normals, cos_min, rows=None, cos=None):
    """(record, seen mask, idx, value, weight, cos) of one view's (R, G, B, 1) per sample point
    (texels or cloud points), whichever engine made them: what fusion takes. rows: px holds
    only these sample points (project_rows), the others are unseen; cos: their incidence
    cosines, when the engine has them already."""
    at = np.arange(len(px)) if rows is None else np.asarray(rows, np.int64)
    if cos is None:  # (every point: no gathered copies of the positions and normals)
        p, n = (positions, normals) if rows is None else (positions[at], normals[at])
        to_cam = view.thermal_from_world.centre - p
        cos = np.einsum("ij,ij->i", to_cam, n) / np.linalg.norm(to_cam, axis=1)
    kernels = compiled_kernels()
    if kernels is not None:  # the same tests in one compiled pass (kernels.decode), in px's own type
        seen = np.zeros(len(positions), bool)
        n = len(px)
        out = np.empty(n, np.int64), np.empty(n, px.dtype), np.empty(n, px.dtype), np.empty(n, cos.dtype)
        with KERNEL_LOCK:
            n_lit, n_grazing, n_edge, k = kernels.decode(px, at, cos, cos_min, px.dtype.type(MIN_WEIGHT), seen, *out)
        return (ViewRecord(view.name, n_lit, k, {"grazing": n_grazing, "edge_or_border": n_edge}), seen,
                *(a[:k] for a in out))
    r, g, b = px[:, 0], px[:, 1], px[:, 2]
    lit = b > 0.0
    grazing = lit & (cos < cos_min)
    edge = lit & ~grazing & (g < MIN_WEIGHT * b)
    use = np.flatnonzero(lit & ~grazing & ~edge)
    # G carries the weight times Cycles' cosine/normalisation factor, B that factor alone
    weight = g[use] / b[use]
    value = r[use] / g[use]
    seen = np.zeros(len(positions), bool)
    seen[at[lit]] = True
    record = ViewRecord(view.name, int(lit.sum()), int(use.size),
                        {"grazing": int(grazing.sum()), "edge_or_border": int(edge.sum())})
    return record, seen, at[use], value, weight, cos[use]


def prepared_image(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """A view's prepared image, (H, W, 3) top-down: R = value * w, G = w, B = 1 where the sensor
    has data (what a projector's Blender image holds, in float32 as there)."""
    valid = np.isfinite(values)
    w = np.where(valid, weights, 0.0).astype(np.float32)
    out = np.zeros(values.shape + (3,), np.float32)
    out[..., 0] = np.where(valid, values, 0.0) * w
    out[..., 1] = w
    out[..., 2] = valid
    return out


def prepared_rgba(values: np.ndarray, weights: np.ndarray, compiled: bool = True, reuse: bool = False) -> np.ndarray:
    """A projector image's pixels, (H, W, 4) float32 C-contiguous with rows bottom-up (Blender's
    order): RGB the prepared image the light samples (prepared_image), A the value itself where the
    sensor has one (0 elsewhere), which R = value * w loses where w is 0 (depth edges, and every
    pixel whose ray misses the mesh): what the scene's orthomosaic fills from. In one compiled pass where numba
    runs (kernels.prepared_rgba, 1 ms a 640 x 512 view), else numpy's passes (12 ms with the
    flip's copy); the same float32 numbers either way. reuse: the compiled pass writes one buffer
    kept from call to call (a scene build copies each view's pixels into Blender at once), not a
    fresh array a view."""
    kernels = compiled_kernels() if compiled else None
    if kernels is not None and values.ndim == 2 and weights.shape == values.shape:
        h, w = values.shape
        values, weights = np.ascontiguousarray(values), np.ascontiguousarray(weights)
        with KERNEL_LOCK:
            out = _scratch("prepared_rgba", h * w, np.float32, 4) if reuse else np.empty((h * w, 4), np.float32)
            out = out.reshape(h, w, 4)
            kernels.prepared_rgba(values, weights, out)
        return out
    rgb = prepared_image(values, weights)
    rgba = np.empty(values.shape + (4,), np.float32)
    rgba[..., :3] = rgb
    rgba[..., 3] = np.where(rgb[..., 2] > 0.5, values, 0.0)
    return np.ascontiguousarray(rgba[::-1])


def prepared_from_blender(pixels: np.ndarray, width: int, height: int) -> np.ndarray:
    """A projector's prepared image (Blender RGBA, rows bottom-up) as (H, W, 3) top-down R, G, B: a
    view of the pixels, not a copy (the bake copies it once, padded beside the depth map)."""
    return np.asarray(pixels, np.float32).reshape(height, width, 4)[::-1, :, :3]


def _taps(xy: np.ndarray, width: int):
    """Flat indices into a 1-pixel zero-padded image of the four bilinear taps, and their weights."""
    fx, fy = xy[:, 0] + 0.5, xy[:, 1] + 0.5  # padded grid: pixel k's centre at k + 1
    i0, j0 = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
    ax, ay = fx - i0, fy - j0
    stride = width + 2
    base = j0 * stride + i0
    return ((base, (1 - ax) * (1 - ay)), (base + 1, ax * (1 - ay)), (base + stride, (1 - ax) * ay),
            (base + stride + 1, ax * ay))


def _padded(image: np.ndarray, fill) -> np.ndarray:
    h, w = image.shape[:2]
    out = np.full((h + 2, w + 2) + image.shape[2:], fill, image.dtype)
    out[1:-1, 1:-1] = image
    return out.reshape((h + 2) * (w + 2), *image.shape[2:])


def blend(prepared: np.ndarray, xy: np.ndarray, lookup: str = "linear") -> np.ndarray:
    """(N, 3) bilinear (or nearest) samples of the prepared image at COLMAP pixel coordinates
    (pixel centres at +0.5) inside [0, W] x [0, H], taps outside the image counting as 0
    (Blender's CLIP extension)."""
    h, w = prepared.shape[:2]
    flat = _padded(np.asarray(prepared, np.float64), 0.0)
    if lookup == "nearest":
        i = np.clip(np.floor(xy[:, 0]).astype(np.int64), -1, w) + 1
        j = np.clip(np.floor(xy[:, 1]).astype(np.int64), -1, h) + 1
        return flat[j * (w + 2) + i]
    out = np.zeros((len(xy), 3), np.float64)
    for index, weight in _taps(xy, w):
        out += weight[:, None] * np.take(flat, index, axis=0)
    return out


def visible(near: np.ndarray, surface: np.ndarray, dist: np.ndarray, exact) -> np.ndarray:
    """Which texels the view sees, from the depth map at each texel's four bilinear taps.

    near: (4, N) depth-map distances at the taps (inf: nothing, or outside the frame); surface:
    their bilinear blend (the depth the map interpolates at the texel's pixel); dist: the texels'
    distances from the camera; exact(rows) -> first-hit distances of rays to those texels, for the
    ones not on one smooth surface."""
    lo, hi = near.min(axis=0), near.max(axis=0)
    with np.errstate(invalid="ignore"):
        smooth = np.isfinite(hi) & (hi - lo <= SMOOTH_JUMP * lo)
        on = smooth & (dist <= surface * (1 + DEPTH_TOLERANCE))
        behind = smooth & (dist > surface * (1 + HIDDEN))
    out = on.copy()
    rough = np.flatnonzero(~(on | behind))
    if rough.size:
        out[rough] = _unblocked(exact(rough), dist[rough])
    return out


def _unblocked(hit: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Whether a ray's first hit (hit) is the texel at dist itself, not a surface before it."""
    return hit >= dist - np.maximum(SELF_HIT * dist, SELF_HIT_M)


def _with_depth(prepared: np.ndarray, depth: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """((H + 2) * (W + 2), 4) float32: the prepared image (padded with 0) and the depth map (padded
    with inf: nothing beyond the frame) side by side, so that one gather per tap reads both (into
    out when given)."""
    h, w = depth.shape
    both = np.empty((h + 2, w + 2, 4), np.float32) if out is None else out.reshape(h + 2, w + 2, 4)
    both[..., :3] = 0.0
    both[..., 3] = np.inf
    both[1:-1, 1:-1, :3] = prepared
    both[1:-1, 1:-1, 3] = depth
    return both.reshape(-1, 4)


def _sample(both: np.ndarray, width: int, prepared: np.ndarray, xy: np.ndarray, lookup: str):
    """(rgb (N, 3), the depth map at the four bilinear taps (4, N), their blend (N,)) at COLMAP
    pixels xy: blend()'s samples of the prepared image and what visible() reads of the depth map,
    from _with_depth's image (both) in one weighted sum over the taps."""
    near = np.empty((4, len(xy)), np.float32)
    blended = np.zeros((len(xy), 4), np.float32)
    with np.errstate(invalid="ignore"):  # 0 x inf past the frame: a depth visible() does not read
        for k, (index, weight) in enumerate(_taps(xy, width)):
            tap = np.take(both, index, axis=0)
            near[k] = tap[:, 3]
            tap *= weight.astype(np.float32)[:, None]
            blended += tap
    rgb = blend(prepared, xy, "nearest") if lookup == "nearest" else blended[:, :3]
    return rgb, near, blended[:, 3]


TILE = 32  # texels per side of a culling tile
FIELD_MARGIN = 1.02  # a camera's field is grown by this much beyond its sampled extent


@dataclass(frozen=True)
class CameraField:
    """Where in front of a camera a point can land in its frame: within `angle` of the optical axis,
    and (when the frame does not reach the horizon) inside `box`, the bounds of x/z and y/z."""

    angle: float  # radians
    box: tuple[float, float, float, float] | None  # umin, umax, vmin, vmax of normalised coordinates

    @staticmethod
    @lru_cache(maxsize=64)
    def of(camera: Camera) -> CameraField:
        """Rays at 2,048 angles up to 89.95 deg on 256 azimuths through the full model, and the
        extent of those landing in the frame with 2 px of margin, grown by 2 % and a step: a
        distortion that folds back (a polynomial past its turning point) is found as the model
        itself projects it."""
        theta = np.radians(np.linspace(0.0, 89.95, 2048))
        phi = np.linspace(0.0, 2 * np.pi, 256, endpoint=False)
        r = np.tan(theta)[:, None]
        uv = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1).reshape(-1, 2)
        with np.errstate(all="ignore"):
            xy = camera.img_from_normalized(uv)
        inside = (np.all(np.isfinite(xy), axis=1) & (xy[:, 0] >= -2) & (xy[:, 0] <= camera.width + 2)
                  & (xy[:, 1] >= -2) & (xy[:, 1] <= camera.height + 2)).reshape(len(theta), len(phi))
        rows = np.flatnonzero(inside.any(axis=1))
        if rows.size == 0:
            return CameraField(0.0, (0.0, 0.0, 0.0, 0.0))
        if rows[-1] >= len(theta) - 2:  # the frame reaches the horizon (a fisheye)
            return CameraField(np.pi / 2, None)
        # The next sample out, and 2 % more: a frame's corner can fall between two azimuths (the
        # tests project a million random directions and find none outside).
        angle = min(float(theta[rows[-1] + 1]) * FIELD_MARGIN, np.pi / 2)
        pts = uv.reshape(len(theta), len(phi), 2)[inside]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        grow = (hi - lo) * (FIELD_MARGIN - 1) + np.tan(angle) * (2 * np.pi / len(phi))
        return CameraField(angle, (float(lo[0] - grow[0]), float(hi[0] + grow[0]), float(lo[1] - grow[1]),
                                   float(hi[1] + grow[1])))

    def planes(self) -> np.ndarray:
        """(4, 3) unit normals of the box's side planes through the centre (outside: n . x > 0)."""
        umin, umax, vmin, vmax = self.box
        n = np.array([[1.0, 0.0, -umax], [-1.0, 0.0, umin], [0.0, 1.0, -vmax], [0.0, -1.0, vmin]])
        return n / np.linalg.norm(n, axis=1, keepdims=True)


@dataclass
class TexelTiles:
    """The texels in TILE x TILE tiles of the texture, each with a bounding sphere, so that a view
    projects only the tiles that reach into its field instead of every texel of the atlas. The
    texels are in the texture's row order, so a tile's texels on one row of the texture are a run
    of consecutive texel rows: a view's rows are the runs of the tiles it keeps, in order."""

    run_start: np.ndarray  # (R + 1,) int64: the first texel row of each run, and the texel count
    run_tile: np.ndarray  # (R,) int32: each run's tile, 0..T-1
    centre: np.ndarray  # (T, 3)
    radius: np.ndarray  # (T,)

    @staticmethod
    def of(covered: np.ndarray, resolution: int, positions: np.ndarray) -> TexelTiles:
        per_side = -(-resolution // TILE)
        key = (covered // resolution // TILE) * per_side + (covered % resolution) // TILE
        # each texel's tile numbered by the rank of its key among those present: np.unique's
        # inverse, without its sort of every texel (the keys are at most per_side^2)
        present = np.bincount(key, minlength=per_side * per_side) > 0
        tile = (np.cumsum(present) - 1)[key]
        counts = np.bincount(tile)
        centre = np.stack([np.bincount(tile, positions[:, k]) for k in range(3)], axis=1) / counts[:, None]
        d = np.zeros(len(tile))
        for k in range(3):  # column by column: norm(axis=1) of an (N, 3) array is several times slower
            d += np.square(positions[:, k] - centre[tile, k])
        d = np.sqrt(d)
        radius = np.zeros(len(counts))
        np.maximum.at(radius, tile, d)
        run_start = np.concatenate([[0], np.flatnonzero(np.diff(tile)) + 1, [len(tile)]]).astype(np.int64)
        return TexelTiles(run_start, tile[run_start[:-1]].astype(np.int32), centre, radius * (1 + 1e-9) + 1e-12)

    def rows_in_field(self, cam_from_world: Rigid3, field: CameraField, reuse: bool = False) -> np.ndarray:
        """Ascending texel rows of the tiles whose sphere reaches into the camera's field. reuse: into
        a scratch buffer kept from call to call (the bake's loop, which is done with them before the
        next view), valid until the next such call."""
        c = cam_from_world.apply(self.centre)
        d = np.linalg.norm(c, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            off_axis = np.arctan2(np.hypot(c[:, 0], c[:, 1]), c[:, 2])
            half = np.arcsin(np.clip(self.radius / d, 0.0, 1.0))
        keep = (d <= self.radius) | (off_axis - half <= field.angle)
        if field.box is not None:
            keep &= np.all(c @ field.planes().T <= self.radius[:, None], axis=1)
        runs = np.flatnonzero(keep[self.run_tile])
        start, length = self.run_start[runs], self.run_start[runs + 1] - self.run_start[runs]
        kernels = compiled_kernels()
        if kernels is None:
            return np.repeat(start - (np.cumsum(length) - length), length) + np.arange(length.sum())
        n = int(length.sum())
        with KERNEL_LOCK:
            out = _scratch("rows_in_field", n, np.int64) if reuse else np.empty(n, np.int64)
            kernels.expand_runs(start, length, out)
        return out


def texel_rows(positions: np.ndarray, normals: np.ndarray, dtype=np.float64) -> np.ndarray:
    """(7, N): each texel's x, y, z, normal x, y, z and normal . position, one contiguous row each.
    A view's work on them is then a (3, 3) x (3, N) matrix product and row arithmetic; numpy runs
    products of (N, 3) arrays an order of magnitude slower. Every use computes in float64; dtype
    float32 halves what a view reads (the loops are bound by memory), for positions that are
    float32 already (a Cycles POSITION bake's): only the normals and their dot product round, by
    6e-8, far below what a cosine weight or the grazing limit can tell."""
    positions, normals = np.asarray(positions, np.float64), np.asarray(normals, np.float64)
    out = np.empty((7, len(positions)), dtype)
    out[:3] = positions.T
    out[3:6] = normals.T
    out[6] = np.einsum("ij,ij->i", positions, normals)
    return out


@lru_cache(maxsize=64)
def _compiled_camera(camera: Camera):
    """pycolmap's camera of the same model and parameters, or None where pycolmap lacks the model."""
    try:
        import pycolmap

        return pycolmap.Camera(model=camera.model, width=camera.width, height=camera.height,
                               params=list(camera.params))
    except (ImportError, ValueError, TypeError, AttributeError):
        return None


def img_from_cam(camera: Camera, points_cam: np.ndarray) -> np.ndarray:
    """camera.img_from_cam, computed by pycolmap's compiled model where it has the model: the same
    functions (tests/test_cameras.py holds them to each other over every model), 10x faster on the
    million points a view projects. NaN where the model cannot project, as cameras.py."""
    compiled = _compiled_camera(camera)
    if compiled is None:
        return camera.img_from_cam(points_cam)
    return np.asarray(compiled.img_from_cam(np.ascontiguousarray(points_cam, np.float64)), np.float64)


def _in_frame(camera: Camera, cam_from_world: Rigid3, texels: np.ndarray, field: CameraField | None = None):
    """(candidates, their COLMAP pixels, distances from the camera, incidence cosines) of the texels
    (texel_rows) whose front the camera faces, in front of it and inside its frame. field: only
    texels inside it go through the camera model (the others cannot land in the frame)."""
    x = cam_from_world.rotation @ texels[:3]
    x += cam_from_world.translation[:, None]
    front = cam_from_world.centre @ texels[3:6] - texels[6]  # n . (centre - x): > 0 faces the camera
    z = x[2]
    ahead = (front > 0) & (z > 0)
    if field is not None and field.box is not None:
        umin, umax, vmin, vmax = field.box
        ahead &= (x[0] >= umin * z) & (x[0] <= umax * z) & (x[1] >= vmin * z) & (x[1] <= vmax * z)
    cand = np.flatnonzero(ahead)
    if cand.size == 0:
        return cand, np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    x_cam = np.take(x, cand, axis=1)
    xy = img_from_cam(camera, x_cam.T)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] <= camera.width) & (xy[:, 1] >= 0) & (xy[:, 1] <= camera.height)
    keep = np.flatnonzero(inside)  # (NaN, where the model cannot project, compares false)
    x_cam = np.take(x_cam, keep, axis=1)
    dist = np.sqrt(x_cam[0] * x_cam[0] + x_cam[1] * x_cam[1] + x_cam[2] * x_cam[2])  # the rotation keeps lengths
    cand = cand[keep]
    return cand, xy[keep], dist, front[cand] / dist


def _hits_towards(texels: np.ndarray, at: np.ndarray, centre: np.ndarray, dist: np.ndarray, first_hit):
    """First-hit distances of the rays from the camera centre towards the texels at (columns of
    texels), dist away."""
    to_texel = np.take(texels[:3], at, axis=1).T - centre
    return first_hit(np.repeat(centre[None], len(at), 0), to_texel / dist[:, None])


def _exact_rays(texels: np.ndarray, cand: np.ndarray, centre: np.ndarray, dist: np.ndarray, first_hit):
    """exact(rows) for visible(): first hits of the rays from the camera centre to those candidates."""
    return lambda rows: _hits_towards(texels, cand[rows], centre, dist[rows], first_hit)


def project_view(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, normals: np.ndarray,
                 prepared: np.ndarray, depth: np.ndarray, first_hit, lookup: str = "linear") -> np.ndarray:
    """(N, 4) what a CameraLight bake of this view writes per texel, up to its cosine factor:
    (R, G, B, 1) of the blend where the camera sees the texel's front inside the frame, else 0.

    depth: the view's depth map; first_hit(origins, directions) -> distance to the first surface
    along each ray (inf: none), for texels at occlusion edges."""
    rows, rgb, _ = project_rows(camera, cam_from_world, texel_rows(positions, normals), prepared, depth,
                                first_hit, lookup)
    px = np.zeros((len(positions), 4), np.float64)
    px[:, 3] = 1.0
    px[rows, :3] = rgb
    return px


BLOCK = 1 << 16  # texels projected at a time: a block's temporaries stay in the cache, and reused
# memory is not paged in anew per view (fresh memory's first touch costs as much as the arithmetic)


def project_rows(camera: Camera, cam_from_world: Rigid3, texels: np.ndarray, prepared: np.ndarray,
                 depth: np.ndarray, first_hit, lookup: str = "linear", rows: np.ndarray | None = None,
                 field: CameraField | None = None, reuse: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """project_view's nonzero rows only: (ascending texel rows the view sees, their (R, G, B), their
    incidence cosines). texels: texel_rows of the bake's texels; rows: the texels to consider
    (TexelTiles.rows_in_field), all by default; field: the camera's CameraField (texels outside it
    skip the camera model); reuse: the compiled loops write the results into scratch buffers kept
    from view to view, valid until the next call (the bake's loop decodes them at once): a view's
    results at 4096^2 are some 100 MB, which fresh would be paged in anew for every view."""
    kernels = compiled_kernels()
    if kernels is not None and lookup != "nearest":  # the loops blend bilinearly; nearest (pixel-ID tests) stays numpy
        return _project_compiled(kernels, camera, cam_from_world, texels, prepared, depth, first_hit, rows, field,
                                 reuse)
    both = _with_depth(prepared, depth)
    n = texels.shape[1] if rows is None else len(rows)

    def project_block(start):
        at = np.arange(start, min(start + BLOCK, n)) if rows is None else np.asarray(rows[start:start + BLOCK])
        block = np.take(texels, at, axis=1)
        cand, xy, dist, cos = _in_frame(camera, cam_from_world, block, field)
        if cand.size == 0:
            return None
        rgb, near, surface = _sample(both, depth.shape[1], prepared, xy, lookup)
        lit = np.flatnonzero(rgb[:, 2] > 0)
        cand, rgb, dist, cos, near, surface = cand[lit], rgb[lit], dist[lit], cos[lit], near[:, lit], surface[lit]
        seen = visible(near, surface, dist, _exact_rays(block, cand, cam_from_world.centre, dist, first_hit))
        return at[cand[seen]], rgb[seen], cos[seen]

    starts = range(0, n, BLOCK)
    if PROJECT_THREADS > 1 and len(starts) > 1:  # numpy's arithmetic and gathers run without the GIL
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(PROJECT_THREADS) as pool:
            parts = [p for p in pool.map(project_block, starts) if p is not None]
    else:
        parts = [p for p in map(project_block, starts) if p is not None]
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
    return tuple(np.concatenate(p) for p in zip(*parts))


_SCRATCH: dict = {}  # name -> buffer reused from view to view (under KERNEL_LOCK): fresh memory's
# first touch costs as much as the loops that fill it


def _scratch(name: str, n: int, dtype, columns: int = 0) -> np.ndarray:
    """A (n,) or (n, columns) array of the named scratch buffer, grown when too small."""
    size = n * max(columns, 1)
    buffer = _SCRATCH.get(name)
    if buffer is None or buffer.size < size or buffer.dtype != np.dtype(dtype):
        buffer = _SCRATCH[name] = np.empty(max(size, 1 << 16), dtype)
    out = buffer[:size]
    return out.reshape(n, columns) if columns else out


# COLMAP models whose img_from_cam the compiled loop applies itself (kernels.project_pass): the
# perspective ones are FULL_OPENCV with some coefficients 0, the fisheyes OPENCV_FISHEYE's
COMPILED_MODELS = {"SIMPLE_PINHOLE": 1, "PINHOLE": 1, "SIMPLE_RADIAL": 1, "RADIAL": 1, "OPENCV": 1, "FULL_OPENCV": 1,
                   "SIMPLE_FISHEYE": 2, "FISHEYE": 2, "SIMPLE_RADIAL_FISHEYE": 2, "RADIAL_FISHEYE": 2,
                   "OPENCV_FISHEYE": 2}


def compiled_model(camera: Camera):
    """(kind, coefficients) of the camera for kernels.project_pass (kernels.PERSPECTIVE or FISHEYE;
    fx, fy, cx, cy and the distortion in FULL_OPENCV's or OPENCV_FISHEYE's order, 0 for the terms the
    model lacks), or None where the loop does not have the model (pycolmap projects those)."""
    kind = COMPILED_MODELS.get(camera.model)
    if kind is None:
        return None
    c = np.zeros(12)
    c[:2], c[2:4] = camera.focal, camera.principal_point
    extra = camera.extra
    c[4:4 + len(extra)] = extra
    return kind, c


def _project_compiled(kernels, camera, cam_from_world, texels, prepared, depth, first_hit, rows, field, reuse=False):
    """project_rows through kernels: the same tests in the same order, each texel once."""
    shape = depth.shape
    rows = np.arange(texels.shape[1]) if rows is None else np.asarray(rows, np.int64)
    n = len(rows)
    has_box = field is not None and field.box is not None
    box = np.asarray(field.box if has_box else (0.0, 0.0, 0.0, 0.0), np.float64)
    rotation = np.ascontiguousarray(cam_from_world.rotation, np.float64)
    translation = np.asarray(cam_from_world.translation, np.float64)
    model = compiled_model(camera)
    with KERNEL_LOCK:
        both = _scratch("both", (shape[0] + 2) * (shape[1] + 2), np.float32, 4)
        kernels.pad_with_depth(prepared, depth, both)  # _with_depth's copy in one pass
        if model is not None:  # one loop over the rows: frame test, camera model, blend, depth test
            at = rows
            rgb, dist = _scratch("rgb", n, np.float64, 3), _scratch("dist", n, np.float64)
            cos, code = _scratch("cos", n, np.float64), _scratch("code", n, np.int8)
            kernels.project_pass(texels, rows, rotation, translation, cam_from_world.centre, box, has_box, *model,
                                 both, shape[1], shape[0], SMOOTH_JUMP, DEPTH_TOLERANCE, HIDDEN, rgb, dist, cos, code)
        else:  # the frame test, pycolmap's model on the candidates, then the blend and depth test
            x, front = _scratch("x", n, np.float64, 3), _scratch("front", n, np.float64)
            ok = _scratch("ok", n, np.bool_)
            kernels.frame_pass(texels, rows, rotation, translation, cam_from_world.centre, box, has_box, x, front, ok)
            x_cam, front_c = _scratch("x_cam", n, np.float64, 3), _scratch("front_c", n, np.float64)
            cand = _scratch("cand", n, np.int64)
            k = kernels.compact(ok, x, front, x_cam, front_c, cand)
            x_cam, front_c, at = x_cam[:k], front_c[:k], rows[cand[:k]]
            xy = np.ascontiguousarray(img_from_cam(camera, x_cam))
            rgb, dist = _scratch("rgb", k, np.float64, 3), _scratch("dist", k, np.float64)
            cos, code = _scratch("cos", k, np.float64), _scratch("code", k, np.int8)
            kernels.sample_pass(xy, x_cam, front_c, both, shape[1], shape[0], SMOOTH_JUMP, DEPTH_TOLERANCE, HIDDEN,
                                rgb, dist, cos, code)
        rough = np.flatnonzero(code == kernels.ROUGH)
        if rough.size:  # an exact ray decides: SEEN where it reaches the texel
            hits = _hits_towards(texels, at[rough], cam_from_world.centre, dist[rough], first_hit)
            code[rough[_unblocked(hits, dist[rough])]] = kernels.SEEN
        counts = np.empty(-(-len(code) // kernels.PICK_CHUNK), np.int64)
        kernels.seen_counts(code, counts)
        starts = np.concatenate([[0], np.cumsum(counts[:-1])]).astype(np.int64)
        m = int(counts.sum())
        if reuse:
            out = (_scratch("rows_out", m, np.int64), _scratch("rgb_out", m, np.float64, 3),
                   _scratch("cos_out", m, np.float64))
        else:  # the caller keeps these
            out = np.empty(m, np.int64), np.empty((m, 3), np.float64), np.empty(m, np.float64)
        kernels.pick(code, at, rgb, cos, starts, *out)
        return out


@dataclass
class TexelTaps:
    """One camera position mapped onto the texels once, for any number of frames: the texels it
    samples (indices into the positions), the flat indices of each one's pixel taps into a
    1-pixel zero-padded frame, the taps' coefficients (summing to 1), and the sample's weight and
    incidence cosine, as decode_samples gives them for a bake of any one frame."""

    texels: np.ndarray  # (n,) int64
    index: np.ndarray  # (n, k) int64
    coefficient: np.ndarray  # (n, k) float64
    weight: np.ndarray  # (n,) float64
    cos: np.ndarray  # (n,)
    shape: tuple  # the frames' (height, width)

    def apply(self, frames: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(F, n) float32 values of frames (F, H, W) at the texels (NaN where a tap with weight has
        none), into `out` when given (a buffer reused from chunk to chunk: a fresh 100 MB array's
        first touch costs as much as the gather). Frame by frame: one frame (a few hundred kB)
        stays in the cache while every texel's taps gather from it; in float32, the stack's own
        type (a sum of four products: a few 1e-6 C off the float64 sum at 20 C), which halves the
        memory traffic this is bound by; frames split over threads (numpy's take and in-place
        arithmetic run without the GIL)."""
        frames = np.asarray(frames, np.float32)
        f, h, w = frames.shape
        index = np.ascontiguousarray(self.index.T)
        coefficient = np.ascontiguousarray(self.coefficient.T, dtype=np.float32)
        out = np.empty((f, len(self.texels)), np.float32) if out is None else out[:f]

        def gather(rows):
            padded = np.zeros((h + 2, w + 2), np.float32)
            tap = np.empty(len(self.texels), np.float32)
            for j in rows:
                padded[1:-1, 1:-1] = frames[j]
                flat = padded.ravel()
                row = out[j]
                flat.take(index[0], out=row)
                row *= coefficient[0]
                for k in range(1, len(index)):
                    flat.take(index[k], out=tap)
                    tap *= coefficient[k]
                    row += tap

        workers = min(GATHER_THREADS, f)
        if workers <= 1:
            gather(range(f))
        else:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(workers) as pool:
                list(pool.map(gather, [range(k, f, workers) for k in range(workers)]))
        return out


def view_taps(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, normals: np.ndarray,
              weights: np.ndarray, valid: np.ndarray, depth: np.ndarray, first_hit, cos_min: float,
              lookup: str = "linear") -> TexelTaps:
    """The mapping of one camera position: the samples a bake of a frame makes (project_view and
    decode_samples: the same texels, visibility, edge weights and incidence limit), kept as pixel
    taps. A bake's value is R / G = sum(tap * w * value) / sum(tap * w), linear in the frame, so
    a frame's samples are its pixels times these coefficients: exactly the bake of that frame.

    weights: the position's edge-weight image; valid: where the sensor has data (H, W)."""
    h, w = valid.shape
    texels = texel_rows(positions, normals)
    cand, xy, dist, cos = _in_frame(camera, cam_from_world, texels)
    empty = TexelTaps(np.zeros(0, np.int64), np.zeros((0, 4), np.int64), np.zeros((0, 4)), np.zeros(0),
                      np.zeros(0), (h, w))
    if cand.size == 0:
        return empty
    flat_w = _padded(np.where(valid, weights, 0.0).astype(np.float64), 0.0)
    flat_v = _padded(valid.astype(np.float64), 0.0)
    bilinear = _taps(xy, w)
    if lookup == "nearest":
        i = np.clip(np.floor(xy[:, 0]).astype(np.int64), -1, w) + 1
        j = np.clip(np.floor(xy[:, 1]).astype(np.int64), -1, h) + 1
        taps = [(j * (w + 2) + i, np.ones(len(xy)))]
    else:
        taps = bilinear
    index = np.stack([ix for ix, _ in taps], axis=1)
    c = np.stack([tw * flat_w[ix] for ix, tw in taps], axis=1)
    g = c.sum(axis=1)
    b = sum(tw * flat_v[ix] for ix, tw in taps)
    lit = np.flatnonzero(b > 0)
    cand, dist, cos, index, c, g, b = cand[lit], dist[lit], cos[lit], index[lit], c[lit], g[lit], b[lit]
    if cand.size == 0:
        return empty
    flat_d = _padded(depth.astype(np.float64), np.inf)
    near = np.stack([np.take(flat_d, ix[lit]) for ix, _ in bilinear])
    with np.errstate(invalid="ignore"):
        surface = sum(tw[lit] * d for (_, tw), d in zip(bilinear, near))
    seen = visible(near, surface, dist,
                   _exact_rays(texels, cand, cam_from_world.centre, dist, first_hit))
    use = seen & (cos >= cos_min) & (g >= MIN_WEIGHT * b)  # decode_samples' grazing and edge rules
    return TexelTaps(cand[use], index[use], c[use] / g[use, None], g[use] / b[use], cos[use], (h, w))
