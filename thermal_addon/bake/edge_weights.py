"""Per-view sample weights: 0 near depth discontinuities and the image border, rising smoothly to 1.

A pixel next to a silhouette (a roof edge against a cold sky, a balcony edge in front of the wall)
mixes two surfaces, and a projected texel sampling it inherits the mix. The depth map of the view
(the distance along each pixel centre's ray to the scene's first triangle: rasterised by
triangles where numba runs and the scene is small enough, PixelGrid; else cast with embree or
trimesh) marks those pixels; the weight is 0 within `margin_px` of them or of the border and
rises with a smoothstep to 1 at 2 * margin_px.

Component boundaries mix too (a pixel on the edge of a window frame reads part frame, part wall)
without any depth jump. With per-triangle component ids, the pixels on either side of a change of
component get weight 0 as well (`component_margin_px`, default half a pixel: only those pixels).
The projector interpolates value * weight and weight alike, so a texel next to the edge averages
only the pure pixels around its sample point; a texel right on the edge is seen by no view.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from functools import cached_property, lru_cache

import numpy as np

from ..base.compiled import KERNEL_LOCK, compiled_kernels
from ..base.conventions import Rigid3
from ..camera.models import Camera

DEPTH_JUMP = 0.03  # neighbours whose depths differ by more than 3 % are a discontinuity
# embree's queries run without the GIL: a view's rays split over threads (a 640x512 depth map:
# 35 ms on one thread, 22 ms on two); below RAY_SPLIT rays a thread's start costs more than it saves
RAY_THREADS = min(os.cpu_count() or 1, 8)
RAY_SPLIT = 1 << 15
# depth maps by triangles (PixelGrid) in scenes of up to this many triangles: a 640 x 512 map by
# triangles costs about 45 ms per million of them here, by embree's rays 35-75 ms whatever their
# number, so the two cross near a million (bench/depth_maps.py); the limit is half that
RASTER_TRIANGLES = 500_000
GNOMONIC_CONE = 0.25  # rays at most 75.5 degrees off the axis (z >= 0.25): the plane z = 1 within 3.9 of its centre
RASTER_SLACK = 1e-9  # a ray this close to a triangle's edge (barycentric) still hits it
# kernels.edge_ramp looks 2 * margin rows up and down from each pixel: 9 rows at the default 2 px
# (3 ms a 640 x 512 view); beyond this reach the whole-frame distance transform of the numpy
# passes (15-20 ms whatever the margin) costs less
EDGE_RAMP_REACH = 24


class SceneRays:
    """Triangles of the whole scene (occluders included) for depth maps."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray | None = None):
        self.labels = None if labels is None else np.asarray(labels, np.int64)  # component id per triangle
        self.vertices = np.asarray(vertices, np.float64)
        self.faces = np.asarray(faces, np.int64)
        self._embree = self._origin = self._scratch = None
        try:  # first hits straight from embree: trimesh's wrapper around it costs 10x embree's own time
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError:
            return
        if len(self.faces):
            # embree is float32: the scene relative to its corner keeps georeferenced coordinates exact
            self._origin = self.vertices.min(axis=0)
            self._embree = rtcore_scene.EmbreeScene()
            TriangleMesh(scene=self._embree, vertices=np.asarray(self.vertices - self._origin, np.float32),
                         indices=np.asarray(self.faces, np.int32))

    @cached_property
    def mesh(self):
        """The triangles as a trimesh (its triangles, face normals), made when asked: importing
        trimesh costs 1.6 s (scipy with it), which a bake whose rays embree casts never needs."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @cached_property
    def intersector(self):
        """trimesh's ray test, for a machine without embree (embreex) or a scene without triangles."""
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector
        except ImportError:
            from trimesh.ray.ray_triangle import RayMeshIntersector
        return RayMeshIntersector(self.mesh)

    @cached_property
    def digest(self) -> str:
        """What the depth maps depend on (the triangles, not their labels): two SceneRays with the
        same digest give the same depth maps, so one cast can serve both (survey_scene, the bake)."""
        import hashlib

        h = hashlib.blake2b(digest_size=16)
        h.update(np.ascontiguousarray(self.vertices, np.float64).tobytes())
        h.update(np.ascontiguousarray(self.faces, np.int64).tobytes())
        return h.hexdigest()

    def _first(self, origins: np.ndarray, directions: np.ndarray, unit: bool = False, within=None):
        """(triangle or -1, distance or inf) of each ray's first hit (unit: the directions are).
        origins: (n, 3), or one (3,) origin for all the rays; within: (n,) the farthest hit each
        unit ray looks for (embree stops there: 5x fewer triangles tested on a cloud's discs)."""
        if self._embree is not None:
            tri, far = self._cast(origins, directions, within)
            if not unit:
                far = far * np.linalg.norm(directions, axis=1)  # in direction lengths
            return tri, np.where(tri >= 0, far, np.inf)
        origins = np.broadcast_to(origins, directions.shape)
        tri = np.full(len(origins), -1, np.int64)
        dist = np.full(len(origins), np.inf)
        t, ray, loc = self.intersector.intersects_id(origins, directions, multiple_hits=False, return_locations=True)
        tri[ray] = t
        dist[ray] = np.linalg.norm(loc - origins[ray], axis=1)
        if within is not None:
            beyond = dist > within
            tri[beyond], dist[beyond] = -1, np.inf
        return tri, dist

    def _cast(self, origins: np.ndarray, directions: np.ndarray, within=None, keys=("primID", "tfar")):
        """embree's hit arrays `keys` (primID, tfar; u, v: the hit's barycentric coordinates on
        its triangle's 2nd and 3rd corners) of rays from origins ((n, 3) or one (3,), world) along
        directions, cast in float32 relative to the scene's corner, over RAY_THREADS."""
        relative = (np.asarray(origins, np.float64) - self._origin).astype(np.float32)
        if relative.ndim == 1:  # one origin for all: filled a column at a time (a broadcast copy takes 10x as long)
            origins = np.empty((len(directions), 3), np.float32)
            for k in range(3):
                origins[:, k] = relative[k]
        else:
            origins = np.ascontiguousarray(np.broadcast_to(relative, directions.shape))
        directions = np.ascontiguousarray(directions, np.float32)
        within = None if within is None else np.ascontiguousarray(within, np.float32)
        n = len(directions)
        if RAY_THREADS < 2 or n < 2 * RAY_SPLIT:
            hit = self._embree.run(origins, directions, dists=within, output=1)
            return tuple(hit[key] for key in keys)
        bounds = np.linspace(0, n, RAY_THREADS + 1).astype(np.int64)
        with ThreadPoolExecutor(RAY_THREADS) as pool:
            hits = list(pool.map(lambda k: self._embree.run(
                origins[bounds[k]:bounds[k + 1]], directions[bounds[k]:bounds[k + 1]],
                dists=None if within is None else within[bounds[k]:bounds[k + 1]], output=1), range(RAY_THREADS)))
        return tuple(np.concatenate([h[key] for h in hits]) for key in keys)

    def first_hits_within(self, origin: np.ndarray, directions: np.ndarray, within: np.ndarray):
        """(triangle or -1, distance or inf) of each unit ray's first hit no farther than within."""
        return self._first(np.asarray(origin, np.float64), np.asarray(directions, np.float64), True, within)

    def first_hit_distance(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Distance along each (unit) ray to the first surface, inf where it hits none."""
        if not len(origins):
            return np.full(0, np.inf)
        return self._first(np.asarray(origins, np.float64), np.asarray(directions, np.float64))[1]

    def first_hits(self, origins: np.ndarray, directions: np.ndarray):
        """(ray index, triangle, barycentric coordinates (k, 3)) of each ray's first hit: embree's
        own hit and coordinates where it is (trimesh's wrapper and its barycentric solve took 1.7 s
        of a 640 x 512 view on a 2-million-triangle surface), else trimesh's ray-triangle test."""
        if self._embree is not None and len(directions):
            tri, u, v = self._cast(origins, directions, keys=("primID", "u", "v"))
            ray = np.flatnonzero(tri >= 0)
            u, v = u[ray].astype(np.float64), v[ray].astype(np.float64)
            return ray, tri[ray].astype(np.int64), np.column_stack([1.0 - u - v, u, v])
        import trimesh

        tri, ray, loc = self.intersector.intersects_id(origins, directions, multiple_hits=False, return_locations=True)
        return ray, tri, trimesh.triangles.points_to_barycentric(self.mesh.triangles[tri], loc)

    def depth_map(self, camera: Camera, cam_from_world: Rigid3, rays_cam=None) -> np.ndarray:
        """Distance along each pixel-centre ray to the first hit (inf where nothing is hit), (H, W)."""
        return self.depth_and_labels(camera, cam_from_world, rays_cam)[0]

    def depth_and_labels(self, camera: Camera, cam_from_world: Rigid3, rays_cam=None):
        """Depth map and the label (component id) of the first hit per pixel (-1: none or no labels).
        rays_cam: unit rays per pixel in the camera frame (pixel_rays), made here when not given."""
        if rays_cam is None:
            rays_cam = pixel_rays(camera)
        kernels = compiled_kernels()
        if kernels is not None and self._rasterise and rays_cam is pixel_rays(camera):
            depth, tri = self._raster_depths(kernels, camera, cam_from_world, rays_cam)
        else:
            tri, depth = self._ray_hits(rays_cam, cam_from_world)
        return self._with_labels(depth, tri, camera)

    def _ray_hits(self, rays_cam: np.ndarray, cam_from_world: Rigid3):
        """(triangle or -1, distance or inf, float64) of each camera-frame unit ray cast from the
        camera's centre (embree, or trimesh); a ray the inverse model could not make is a miss."""
        world_from_cam = cam_from_world.inverse()
        dirs = rays_cam @ world_from_cam.rotation.T
        # a pixel the inverse model cannot map has a NaN ray, and a rotation spreads a NaN to every
        # component: one column says which rays exist (all three: 3x the time, same answer)
        ok = np.isfinite(dirs[:, 0])
        if ok.all():  # every pixel has a ray (the usual case): the hits are the map, no scatter
            tri, dist = self._first(world_from_cam.translation, dirs, unit=True)
            return tri, np.asarray(dist, np.float64)
        ok = np.flatnonzero(ok)
        depth = np.full(len(dirs), np.inf)
        tri = np.full(len(dirs), -1, np.int64)
        if ok.size:
            tri[ok], depth[ok] = self._first(world_from_cam.translation, dirs[ok], unit=True)
        return tri, depth

    def _with_labels(self, depth, tri, camera: Camera):
        """(depth, labels) as (H, W) maps from each pixel's depth and triangle (-1: none)."""
        if self.labels is not None and len(self.labels):
            labels = np.take(self.labels, tri, mode="clip")
            labels[tri < 0] = -1
        else:
            labels = np.full(len(tri), -1, np.int64)
        shape = (camera.height, camera.width)
        return depth.reshape(shape), labels.reshape(shape)

    @cached_property
    def _rasterise(self) -> bool:
        """Whether depth maps are made by triangles (PixelGrid, kernels.depth_raster) rather than
        by embree's rays: where the scene has fewer triangles than RASTER_TRIANGLES; a view's
        cost grows with the triangles there, a ray's only with their logarithm."""
        return 0 < len(self.faces) <= RASTER_TRIANGLES

    def _raster_depths(self, kernels, camera: Camera, cam_from_world: Rigid3, rays_cam: np.ndarray):
        """(depth, triangle) per pixel, flat: the grid's pixels rasterised (kernels.depth_raster),
        those outside its cone cast as rays, and those without a ray (NaN) left as misses.
        rays_cam: the camera's pixel_rays, which its PixelGrid holds in cell order."""
        grid = pixel_grid(camera)
        depth = np.full(len(rays_cam), np.inf)
        tri = np.full(len(rays_cam), -1, np.int64)
        if self._scratch is None:
            self._scratch = np.empty((len(self.vertices), 3))  # kept: no fresh pages per view
        with KERNEL_LOCK:
            kernels.depth_raster(self.vertices, self.faces, np.ascontiguousarray(cam_from_world.rotation, np.float64),
                                 np.asarray(cam_from_world.translation, np.float64), grid.axes, grid.cell_start,
                                 grid.rays, grid.pixel, max(1, kernels.numba.get_num_threads()),
                                 RASTER_SLACK, self._scratch, depth, tri)
        if grid.outside.size:
            tri[grid.outside], depth[grid.outside] = self._ray_hits(rays_cam[grid.outside], cam_from_world)
        return depth, tri


@lru_cache(maxsize=16)
def pixel_rays(camera: Camera) -> np.ndarray:
    """(H * W, 3) unit rays of the pixel centres in the camera frame, read-only. Kept per camera
    for the process: the inverse model costs 0.35 s for a 640x512 frame (Newton iterations), and
    the scene build's edge weights, the bake's depth maps and validate ask for the same rays."""
    cols, rows = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    rays = camera.ray_from_img(np.column_stack([cols.ravel() + 0.5, rows.ravel() + 0.5]))
    rays.setflags(write=False)
    return rays


class PixelGrid:
    """A camera's pixels binned by where their rays cross the plane z = 1 in front of it (the
    gnomonic point x / z, y / z), for depth maps made by triangles (kernels.depth_raster).

    embree casts each ray through its Python binding one at a time (a 640 x 512 depth map of the
    facade's ten triangles: 23-30 ms); by triangles, the same map takes under a millisecond. The
    gnomonic projection is the one that keeps a triangle a triangle: its edges are straight
    there for any lens, so the triangle's box there bounds the rays that can hit it, and each of
    them gets the exact ray-triangle test. Rays steeper than GNOMONIC_CONE (a wide fisheye's
    rim, where the plane's points run off to infinity) are cast with embree as before."""

    def __init__(self, rays_cam: np.ndarray, width: int, height: int):
        x, y, z = (rays_cam[:, k] for k in range(3))
        with np.errstate(invalid="ignore"):
            inside = z >= GNOMONIC_CONE
            self.outside = np.flatnonzero(np.isfinite(z) & ~inside)
        index = np.flatnonzero(inside)
        z_in = z[index]
        gx, gy = x[index] / z_in, y[index] / z_in  # a column at a time: numpy's (n, 2) reductions are 5x slower
        nx, ny = max(1, width // 2), max(1, height // 2)  # cells of about 2 x 2 pixels
        lo = np.array([gx.min(), gy.min()]) if len(index) else np.zeros(2)
        extent = (np.array([gx.max(), gy.max()]) - lo) if len(index) else np.ones(2)
        inv = np.array([nx, ny]) / np.where(extent > 0, extent, 1.0)
        # the kernel's own formula for a point's cell, so that a point in a box is in its cells
        cx = np.minimum(np.floor((gx - lo[0]) * inv[0]), nx - 1).astype(np.int64)
        cy = np.minimum(np.floor((gy - lo[1]) * inv[1]), ny - 1).astype(np.int64)
        cell = cy * nx + cx
        order = np.argsort(cell, kind="stable")
        self.cell_start = np.concatenate([[0], np.cumsum(np.bincount(cell, minlength=nx * ny))]).astype(np.int64)
        self.rays = np.ascontiguousarray(rays_cam[index[order]], np.float64)
        self.pixel = index[order].astype(np.int64)
        self.axes = np.array([lo[0], lo[1], inv[0], inv[1], nx, ny], np.float64)


@lru_cache(maxsize=16)
def pixel_grid(camera: Camera) -> PixelGrid:
    """The PixelGrid of a camera's pixel_rays, kept for the process as its rays are."""
    return PixelGrid(pixel_rays(camera), camera.width, camera.height)


def discontinuities(depth: np.ndarray, jump: float = DEPTH_JUMP) -> np.ndarray:
    """Pixels on either side of a depth jump (a hit next to a miss counts too)."""
    edge = np.zeros(depth.shape, dtype=bool)
    for axis in (0, 1):
        a = np.moveaxis(depth, axis, 0)
        d1, d2 = a[:-1], a[1:]
        with np.errstate(invalid="ignore"):
            near = np.minimum(d1, d2)
            jumpy = (np.isinf(d1) != np.isinf(d2)) | (np.abs(d1 - d2) > jump * near)
        e = np.moveaxis(edge, axis, 0)
        e[:-1] |= jumpy
        e[1:] |= jumpy
    return edge


def label_changes(labels: np.ndarray) -> np.ndarray:
    """Pixels on either side of a change of label (misses, -1, are the depth map's business)."""
    edge = np.zeros(labels.shape, dtype=bool)
    for axis in (0, 1):
        a = np.moveaxis(labels, axis, 0)
        d1, d2 = a[:-1], a[1:]
        change = (d1 != d2) & (d1 >= 0) & (d2 >= 0)
        e = np.moveaxis(edge, axis, 0)
        e[:-1] |= change
        e[1:] |= change
    return edge


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@lru_cache(maxsize=16)
def _border_distance(h: int, w: int) -> np.ndarray:
    """float32 (h, w): each pixel centre's distance to the frame's border, read-only (kept per
    frame size: the same for every view of a camera)."""
    rows, cols = np.mgrid[0:h, 0:w]
    d = np.minimum.reduce([cols + 0.5, w - cols - 0.5, rows + 0.5, h - rows - 0.5]).astype(np.float32)
    d.setflags(write=False)
    return d


def _edge_distance(free: np.ndarray) -> np.ndarray:
    """float32: each pixel centre's distance to the nearest pixel where free is 0 (an edge pixel;
    inf where there is none)."""
    import cv2

    if free.all():
        return np.full(free.shape, np.inf, np.float32)
    return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _ramp(edge: np.ndarray, margin_px: float, dist_border=None) -> np.ndarray:
    """float32: 0 within margin_px of an edge pixel centre (or the border), smoothstep to 1 at
    twice that (in float32, the weights' own precision, as OpenCV's distances are)."""
    d = _edge_distance((~edge).astype(np.uint8))
    if dist_border is not None:
        np.minimum(d, dist_border, out=d)
    margin = np.float32(margin_px)
    return smoothstep((d - margin) / margin)


def weight_image(depth: np.ndarray, margin_px: float, labels: np.ndarray | None = None,
                 component_margin_px: float = 0.0) -> np.ndarray:
    """float32 (H, W) weights from a depth map (and component labels); all ones when both margins are 0."""
    kernels = compiled_kernels()
    if kernels is not None and _ramp_reach(margin_px) <= EDGE_RAMP_REACH:
        return _weights_compiled(kernels, depth, margin_px, labels, component_margin_px)
    return weights_numpy(depth, margin_px, labels, component_margin_px)


def _ramp_reach(margin_px: float) -> int:
    """The rows kernels.edge_ramp looks up and down from each pixel: where a margin's ramp ends."""
    return int(np.ceil(2 * margin_px))


def _weights_compiled(kernels, depth, margin_px, labels, component_margin_px):
    """weights_numpy's numbers from compiled passes (a 640 x 512 view's numpy passes took 15-20 ms,
    the edge pass, OpenCV's distance transform and the ramp 6.5 ms, kernels.edge_ramp 2-3 ms)."""
    h, w = depth.shape
    use_labels = labels is not None and component_margin_px > 0
    label_edge = np.empty((h, w) if use_labels else (1, 1), bool)  # (both passes write every pixel of it)
    lab = labels if use_labels else np.zeros((1, 1), np.int64)
    jump = depth.dtype.type(DEPTH_JUMP)
    # the ramp ends within a pixel: 0 on the edge's pixels, 1 beyond (else a ramp of its own)
    label_zero = use_labels and 2 * component_margin_px <= 1
    if margin_px > 0:
        weight = np.empty((h, w), np.float32)
        with KERNEL_LOCK:
            kernels.edge_ramp(depth, lab, jump, use_labels, label_zero, np.float32(margin_px),
                              _ramp_reach(margin_px), np.empty((h, w), np.int32), label_edge, weight)
    else:
        weight = np.ones((h, w), np.float32)
        if use_labels:
            with KERNEL_LOCK:
                kernels.label_edges(labels, label_edge)
            if label_zero:
                weight[label_edge] = 0.0
    if use_labels and not label_zero:
        np.minimum(weight, _ramp(label_edge, component_margin_px), out=weight)
    return weight


def weights_numpy(depth: np.ndarray, margin_px: float, labels: np.ndarray | None = None,
                  component_margin_px: float = 0.0) -> np.ndarray:
    """weight_image's numpy passes: where numba cannot run, and what the compiled passes are held to."""
    h, w = depth.shape
    weight = np.ones((h, w), np.float32)
    if margin_px > 0:
        weight = _ramp(discontinuities(depth), margin_px, _border_distance(h, w))
        weight[np.isinf(depth)] = 0.0
    if labels is not None and component_margin_px > 0:
        np.minimum(weight, _ramp(label_changes(labels), component_margin_px), out=weight)
    return weight
