"""The projection engine on a point cloud: a view's samples at every point, without a mesh.

The samples are the projection engine's: the exact camera model at each point, the blend of the
view's prepared image (values times edge weights), decoded and fused by the same code as a mesh
bake. What a mesh gave, a cloud has to give itself:
- Visibility: the points are splatted into a per-view depth buffer, each as a disc of its local
  spacing (the distance to its nearest neighbours) seen from that view, at the quantised pixel
  radii SPLAT_RADII_PX (a min filter per radius; OpenCV's erode). A point is seen when it is no
  farther than that buffer at its pixel, within the depth a disc of its size spans on a surface
  seen at its incidence angle. A balcony in front of a wall covers the wall's pixels with nearer
  depths, so the wall behind it is hidden. That tolerance must allow for a flat disc's whole
  depth span at a grazing view, which lets the ground under a wall or a slab's underside pass
  for the near surface; so each disc is also splatted oriented, in its point's tangent plane
  (seen_on_surfaces), and a point must lie on the nearest of those planes along its pixel's ray.
  The discs reach each point's 4th nearest neighbour (splat_spacing): with the mean spacing, a
  cloud sampled at random leaves holes between discs that what lies behind shows through.
  (A voxel ray march or a mesh reconstructed only for
  occlusion were the alternatives; the splat buffer needs nothing the cloud does not have, and
  its depth map also gives the edge weights, as a mesh's depth map does.)
- Normals: from the file, else the smallest principal axis of each point's NEIGHBOURS nearest
  points; their sign is voted by the views that see the point (a plane seen from one side).
- Neighbours: OpenCV's FLANN single k-d tree (exact, deterministic), so no SciPy in the extension.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..bake.edge_weights import weight_image
from ..bake.projection import blend, img_from_cam, prepared_image
from ..base.conventions import Rigid3
from ..camera.models import Camera

NEIGHBOURS = 12  # points of the local plane fit (normals) and of the spacing estimate (the first 4)
SPLAT_RADII_PX = (0, 1, 2, 3, 5, 8)  # disc radii a point is splatted at, rounded up to one of these
DEPTH_SLACK = 1e-3  # relative depth a point may lie behind the buffer (float32 depths, camera noise)
MAX_SLOPE = 4.0  # tan of the steepest incidence the depth tolerance allows for (76 deg)
# how far behind the nearest oriented disc at its pixel a point may lie: SURFACE_SLACK of its disc
# (spacing + one pixel's footprint), a flat part and a part per unit of its incidence's tangent
# (the estimated normals' error, whose planes are tilted as they are), plus NOISE_SIGMAS times
# the cloud's median noise about its planes (0 on a clean scan; a sparse COLMAP model's points
# scatter by decimetres), along the ray. Measured on a random cloud with occluders and on the
# real survey's sparse points (tests/test_hostile_inputs.py, tests/test_points.py).
SURFACE_SLACK = (0.05, 0.02)
NOISE_SIGMAS = 10.0
# a point whose neighbours lie farther than this (RMS, in spacings) from its fitted plane (at a
# crease or an edge: a plane fit across two surfaces) keeps the flat test alone. On the facade
# cloud the oriented test without this loses 3.7 % of the true samples, all at creases; with it,
# 0.3 %, while the never-seen points painted in the occluder test rise from 2.9 % to 13 %.
NORMAL_TRUST = 0.3
SUPERSAMPLE = 1  # sub-pixels per pixel side of the oriented buffer (2: 1.5 % for 1.8 %, at twice the time)


def neighbours(points: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(distances (n, k), indices (n, k)) of each point's k nearest other points."""
    import cv2

    data = np.ascontiguousarray(points - points.mean(axis=0), np.float32)
    k = int(min(k, len(points) - 1))
    if k < 1:
        return np.zeros((len(points), 0)), np.zeros((len(points), 0), np.int64)
    # FLANN's single k-d tree (KDTREE_SINGLE): exact with unlimited checks, and deterministic; the
    # randomised forest (KDTREE) picks other neighbours among equidistant ones from run to run
    index = cv2.flann_Index(data, {"algorithm": 4, "leaf_max_size": 10})
    idx, dist2 = index.knnSearch(data, k + 1, params={"checks": -1})  # -1: exact search
    return np.sqrt(np.maximum(dist2[:, 1:], 0)).astype(np.float64), idx[:, 1:].astype(np.int64)


def local_spacing(dist: np.ndarray) -> np.ndarray:
    """Each point's spacing: the mean distance to its 4 nearest neighbours (the disc it stands for)."""
    return dist[:, :4].mean(axis=1)


def splat_spacing(dist: np.ndarray) -> np.ndarray:
    """Each point's disc in the splat buffers: the distance to the farthest of its 4 nearest
    neighbours. On a grid that is its spacing; in a cloud sampled at random (a scan, a
    photogrammetry cloud) the mean spacing leaves one pixel in eight between discs open, and
    what lies behind a surface shows through its holes."""
    return dist[:, :4].max(axis=1)


def plane_normals(points: np.ndarray, idx: np.ndarray, rows=None) -> np.ndarray:
    """Unit normals (unsigned) of the neighbourhoods idx (one row of neighbour indices per point,
    of every point, or of the points `rows`): the smallest principal axis."""
    centre = points if rows is None else points[np.asarray(rows)]
    hood = points[idx] - centre[:, None, :]
    cov = np.einsum("nki,nkj->nij", hood, hood)
    _, vectors = np.linalg.eigh(cov)  # ascending eigenvalues
    return vectors[:, :, 0]


def roughness(points: np.ndarray, idx: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Each point's roughness: the RMS distance of its neighbours (idx) from its tangent plane (the
    cloud's noise there: a scanner's millimetres, a sparse model's decimetres)."""
    out = np.empty(len(points))
    for start in range(0, len(points), 1 << 18):  # in blocks: the neighbourhoods of a million points are 300 MB
        rows = slice(start, start + (1 << 18))
        hood = points[idx[rows]] - points[rows, None, :]
        out[rows] = np.sqrt(np.mean(np.einsum("nki,ni->nk", hood, normals[rows]) ** 2, axis=1))
    return out


def splat_depth(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, spacing: np.ndarray):
    """The view's depth buffer (H, W float64 distances, inf where no point), and per point its
    pixel (flat index, -1 outside the frame), COLMAP pixel coordinates and distance."""
    h, w = camera.height, camera.width
    x_cam = cam_from_world.apply(positions)
    n = len(positions)
    pixel = np.full(n, -1, np.int64)
    xy = np.full((n, 2), np.nan)
    dist = np.linalg.norm(positions - cam_from_world.centre, axis=1)
    front = np.flatnonzero(x_cam[:, 2] > 0)
    if front.size:  # pycolmap's compiled model where it has the camera's (10x numpy's, the same numbers)
        xy[front] = img_from_cam(camera, x_cam[front])
    inside = np.all(np.isfinite(xy), axis=1) & (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
    rows = np.flatnonzero(inside)
    col, row = np.floor(xy[rows, 0]).astype(np.int64), np.floor(xy[rows, 1]).astype(np.int64)
    pixel[rows] = row * w + col
    depth = np.full(h * w, np.inf, np.float32)
    if rows.size:
        import cv2

        f = float(np.mean(camera.focal))
        radius = spacing[rows] * f / dist[rows]
        level = np.searchsorted(np.asarray(SPLAT_RADII_PX, float), np.minimum(radius, SPLAT_RADII_PX[-1]) - 0.5)
        for k, r in enumerate(SPLAT_RADII_PX):
            sel = rows[level == k]
            if not sel.size:
                continue
            order = sel[np.argsort(-dist[sel])]  # farthest first: the nearest is written last
            layer = np.full(h * w, np.inf, np.float32)
            layer[pixel[order]] = dist[order]
            if r:
                disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                layer = cv2.erode(layer.reshape(h, w), disc, borderType=cv2.BORDER_CONSTANT,
                                  borderValue=float("inf")).ravel()
            np.minimum(depth, layer, out=depth)
    return depth.reshape(h, w).astype(np.float64), pixel, xy, dist


def fill_holes(depth: np.ndarray, radius: int = SPLAT_RADII_PX[-1]) -> np.ndarray:
    """The depth buffer with gaps between splats (narrower than a disc of `radius` px) filled by the
    nearest depth around them, and the cloud's outline kept (a morphological closing of the
    covered pixels): the edge weights then see the cloud's real depth edges, not its sampling."""
    import cv2

    covered = np.isfinite(depth).astype(np.uint8)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    closed = cv2.morphologyEx(covered, cv2.MORPH_CLOSE, disc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    gaps = (closed > 0) & (covered == 0)
    if not gaps.any():
        return depth
    nearest = cv2.erode(depth.astype(np.float32), disc, borderType=cv2.BORDER_CONSTANT, borderValue=float("inf"))
    out = depth.copy()
    out[gaps] = nearest[gaps]
    return out


def seen_in_buffer(depth: np.ndarray, pixel: np.ndarray, dist: np.ndarray, spacing: np.ndarray, f: float,
                   slope: np.ndarray | float = MAX_SLOPE) -> np.ndarray:
    """Which points the buffer shows: no farther than it at their pixel, within the depth a disc
    of (spacing + one pixel's footprint) spans at the given slope (tan of the incidence)."""
    out = np.zeros(len(pixel), bool)
    rows = np.flatnonzero(pixel >= 0)
    footprint = spacing[rows] + dist[rows] / f
    tolerance = footprint * (1.0 + np.minimum(np.asarray(slope, float)[rows] if np.ndim(slope) else slope,
                                              MAX_SLOPE)) + DEPTH_SLACK * dist[rows]
    out[rows] = dist[rows] <= depth.ravel()[pixel[rows]] + tolerance
    return out


def _disc_offsets(r: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) offsets of the pixels of a disc of radius r: the flat buffer's structuring element."""
    import cv2

    dy, dx = np.nonzero(cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return dy - r, dx - r


@lru_cache(maxsize=16)
def subpixel_rays(camera: Camera, factor: int) -> np.ndarray:
    """(H * factor * W * factor, 3) unit rays of the centres of each pixel's factor x factor
    sub-pixels, camera frame, row-major; kept per camera (the inverse model is the slow part)."""
    h, w = camera.height * factor, camera.width * factor
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    rays = camera.ray_from_img(np.column_stack([(cols.ravel() + 0.5) / factor, (rows.ravel() + 0.5) / factor]))
    rays.setflags(write=False)
    return rays


def seen_on_surfaces(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, normals: np.ndarray,
                     spacing: np.ndarray, xy: np.ndarray, dist: np.ndarray, slope: np.ndarray,
                     rows: np.ndarray, noise: float = 0.0, rough: np.ndarray | None = None) -> np.ndarray:
    """Which of the points `rows` (inside the frame) no oriented disc hides. Each point's disc
    (of its spacing, as in the flat buffer) lies in the plane of its (unsigned) normal; its depth
    at every sub-pixel centre (SUPERSAMPLE per pixel side) is that plane's along the sub-pixel's
    ray, clipped to the depth the flat disc may span; a point is seen when, at its own
    sub-pixel's centre, its own plane is no farther than the nearest disc there by more than
    SURFACE_SLACK of its disc. The flat buffer's tolerance must allow for a disc's whole depth
    span at the incidence, so behind a wall seen square-on the ground under it, or a slab's
    underside, passes for the near surface at a grazing view; comparing planes along one ray
    leaves only the error of the normals, and the sub-pixels a crease's straddling pixel. rough:
    each point's roughness (roughness()); a point beyond NORMAL_TRUST has no plane to trust and
    keeps the flat test's answer."""
    out = np.zeros(len(positions), bool)
    if not rows.size:
        return out
    if rough is not None:  # a plane fit across a crease or an edge is no plane to compare along a ray
        out[rows[rough[rows] > NORMAL_TRUST * spacing[rows]]] = True
        rows = rows[rough[rows] <= NORMAL_TRUST * spacing[rows]]
        if not rows.size:
            return out
    s = SUPERSAMPLE
    h, w = camera.height * s, camera.width * s
    f = float(np.mean(camera.focal))
    rays = subpixel_rays(camera, s)
    x_cam = cam_from_world.apply(positions[rows])
    n_cam = np.asarray(normals[rows], np.float64) @ cam_from_world.rotation.T
    offset = np.einsum("ij,ij->i", n_cam, x_cam)  # the plane: n . x = offset (camera frame)
    d = dist[rows]
    disc = spacing[rows] + d / f
    span = disc * (1.0 + np.minimum(slope[rows], MAX_SLOPE)) + DEPTH_SLACK * d
    lo, hi = d - span, d + span
    row = np.clip(np.floor(xy[rows, 1] * s).astype(np.int64), 0, h - 1)
    col = np.clip(np.floor(xy[rows, 0] * s).astype(np.int64), 0, w - 1)

    def plane_depth(sel, at):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = offset[sel] / np.einsum("ij,ij->i", n_cam[sel], rays[at])
        # edge-on or behind: the flat disc's far end (the plane says nothing nearer there)
        t = np.where(np.isfinite(t) & (t > 0), t, hi[sel])
        return np.clip(t, lo[sel], hi[sel])

    buffer = np.full(h * w, np.inf)
    # the flat buffer's disc radii (SPLAT_RADII_PX), in sub-pixels
    level = np.searchsorted(np.asarray(SPLAT_RADII_PX, float),
                            np.minimum(spacing[rows] * f / d, SPLAT_RADII_PX[-1]) - 0.5)
    for k, r in enumerate(SPLAT_RADII_PX):
        sel = np.flatnonzero(level == k)
        if not sel.size:
            continue
        exact = (spacing[rows[sel]] * f / d[sel] * s + 0.5) ** 2  # each disc's own radius, not the level's
        for dy, dx in zip(*_disc_offsets(r * s + (s - 1) // 2)):
            rr, cc = row[sel] + dy, col[sel] + dx
            ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
            if dy or dx:
                ok &= dy * dy + dx * dx <= exact
            at = rr[ok] * w + cc[ok]
            np.minimum.at(buffer, at, plane_depth(sel[ok], at))
    at = row * w + col
    own = plane_depth(np.arange(rows.size), at)
    tilt = np.minimum(slope[rows], MAX_SLOPE)
    slack = disc * (SURFACE_SLACK[0] + SURFACE_SLACK[1] * tilt)
    if noise:  # the cloud's own noise, along the ray
        slack += NOISE_SIGMAS * noise * (1.0 + tilt)
    out[rows] = own <= buffer[at] + slack + DEPTH_SLACK * d
    return out


def incidence(cam_from_world: Rigid3, positions: np.ndarray, normals: np.ndarray, dist: np.ndarray):
    """(cos, slope) per point: the cosine between its normal and the way to the camera, and the
    tan of the unsigned normal's incidence (capped where the view is edge-on)."""
    cos = np.einsum("ij,ij->i", cam_from_world.centre - positions, normals) / np.maximum(dist, 1e-12)
    c = np.abs(cos)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.sqrt(np.maximum(1.0 - c * c, 0.0)) / np.maximum(c, 1e-6)
    return cos, slope


def visible(camera: Camera, cam_from_world: Rigid3, positions, normals, spacing, noise: float = 0.0, rough=None):
    """(seen, cos, depth buffer, xy) of one view: the points both the flat splat buffer and the
    oriented discs show (normals unsigned: their incidence sizes the tolerances)."""
    depth, pixel, xy, dist = splat_depth(camera, cam_from_world, positions, spacing)
    cos, slope = incidence(cam_from_world, positions, normals, dist)
    seen = seen_in_buffer(depth, pixel, dist, spacing, float(np.mean(camera.focal)), slope)
    seen &= seen_on_surfaces(camera, cam_from_world, positions, normals, spacing, xy, dist, slope,
                             np.flatnonzero(seen), noise, rough)
    return seen, cos, depth, xy


def orient_normals(normals: np.ndarray, votes: np.ndarray) -> np.ndarray:
    """Flip each normal whose views voted for its other side (votes: sum over the views that see
    the point of sign(normal . towards the camera))."""
    return np.where((votes < 0)[:, None], -normals, normals)


def view_votes(camera: Camera, cam_from_world: Rigid3, positions, normals, spacing,
               noise: float = 0.0, rough=None) -> np.ndarray:
    """+1 / -1 per point this view sees (normals: unsigned, as estimated), 0 elsewhere."""
    seen, cos = visible(camera, cam_from_world, positions, normals, spacing, noise, rough)[:2]
    return np.where(seen, np.sign(cos), 0).astype(np.int8)


def project_points(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, normals: np.ndarray,
                   spacing: np.ndarray, values: np.ndarray, edge_margin_px: float, lookup: str = "linear",
                   noise: float = 0.0, rough=None):
    """(N, 4) what a CameraLight bake of this view would write per point (the projection
    engine's layout: R, G, B of the prepared image's blend where the view sees the point's front
    inside the frame, else 0), and the view's splat depth buffer."""
    n = len(positions)
    px = np.zeros((n, 4), np.float64)
    px[:, 3] = 1.0
    seen, cos, depth, xy = visible(camera, cam_from_world, positions, normals, spacing, noise, rough)
    cand = np.flatnonzero(seen & (cos > 0))
    if cand.size:
        weights = weight_image(fill_holes(depth), edge_margin_px)
        rgb = blend(prepared_image(values, weights), xy[cand], lookup)
        lit = rgb[:, 2] > 0
        px[cand[lit], :3] = rgb[lit]
    return px, depth


def point_picture(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, colours: np.ndarray,
                  background: int = 255, gap_px: int = 3) -> np.ndarray:
    """(H, W, 3) uint8 picture of the cloud from a camera: the nearest point at each pixel in its
    colour (uint8 (n, 3)); gaps between points narrower than gap_px are painted in from around
    them (OpenCV's inpainting), the background stays."""
    import cv2

    h, w = camera.height, camera.width
    _, pixel, _, dist = splat_depth(camera, cam_from_world, positions, np.zeros(len(positions)))
    rows = np.flatnonzero(pixel >= 0)
    order = rows[np.argsort(-dist[rows])]  # far to near: the nearest is written last
    img = np.full((h * w, 3), background, np.uint8)
    covered = np.zeros(h * w, np.uint8)
    img[pixel[order]] = colours[order]
    covered[pixel[order]] = 1
    img, covered = img.reshape(h, w, 3), covered.reshape(h, w)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap_px + 1, 2 * gap_px + 1))
    gaps = (cv2.morphologyEx(covered, cv2.MORPH_CLOSE, disc) > 0) & (covered == 0)
    if gaps.any():
        img = cv2.inpaint(img, gaps.astype(np.uint8), gap_px, cv2.INPAINT_TELEA)
    return img


def points_in_view(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, spacing: np.ndarray,
                   *values: np.ndarray) -> list[np.ndarray]:
    """Per array of point values, an (H, W) float64 image: the mean value of the points the view
    sees at each pixel (the splat buffer's visibility, at any incidence: no normals needed), NaN
    where it sees none with a value. One splat buffer serves every array."""
    h, w = camera.height, camera.width
    depth, pixel, _, dist = splat_depth(camera, cam_from_world, positions, spacing)
    seen = seen_in_buffer(depth, pixel, dist, spacing, float(np.mean(camera.focal)))
    images = []
    for v in values:
        use = seen & np.isfinite(v)
        total = np.bincount(pixel[use], np.asarray(v, np.float64)[use], minlength=h * w)
        count = np.bincount(pixel[use], minlength=h * w)
        with np.errstate(invalid="ignore", divide="ignore"):
            images.append(np.where(count > 0, total / count, np.nan).reshape(h, w))
    return images
