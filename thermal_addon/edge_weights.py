"""Per-view sample weights: 0 near depth discontinuities and the image border, rising smoothly to 1.

A pixel next to a silhouette (a roof edge against a cold sky, a balcony edge in front of the wall)
mixes two surfaces, and a projected texel sampling it inherits the mix. The depth map of the view
(one ray per pixel centre, cast with trimesh/embree against the scene's triangles) marks those
pixels; the weight is 0 within `margin_px` of them or of the border and rises with a smoothstep
to 1 at 2 * margin_px.
"""

from __future__ import annotations

import numpy as np

from .cameras import Camera
from .conventions import Rigid3

DEPTH_JUMP = 0.03  # neighbours whose depths differ by more than 3 % are a discontinuity


class SceneRays:
    """Triangles of the whole scene (occluders included) for depth maps."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        import trimesh

        self.mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector
        except ImportError:
            from trimesh.ray.ray_triangle import RayMeshIntersector
        self.intersector = RayMeshIntersector(self.mesh)

    def depth_map(self, camera: Camera, cam_from_world: Rigid3, rays_cam=None) -> np.ndarray:
        """Distance along each pixel-centre ray to the first hit (inf where nothing is hit), (H, W)."""
        if rays_cam is None:
            rays_cam = pixel_rays(camera)
        world_from_cam = cam_from_world.inverse()
        dirs = rays_cam @ world_from_cam.rotation.T
        ok = np.all(np.isfinite(dirs), axis=1)
        depth = np.full(len(dirs), np.inf)
        origins = np.repeat(world_from_cam.translation[None], int(ok.sum()), 0)
        tri, ray, loc = self.intersector.intersects_id(origins, dirs[ok], multiple_hits=False, return_locations=True)
        idx = np.flatnonzero(ok)[ray]
        depth[idx] = np.linalg.norm(loc - world_from_cam.translation, axis=1)
        return depth.reshape(camera.height, camera.width)


def pixel_rays(camera: Camera) -> np.ndarray:
    cols, rows = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    return camera.ray_from_img(np.column_stack([cols.ravel() + 0.5, rows.ravel() + 0.5]))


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


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def weight_image(depth: np.ndarray, margin_px: float) -> np.ndarray:
    """float32 (H, W) weights from a depth map; all ones when margin_px is 0."""
    h, w = depth.shape
    if margin_px <= 0:
        return np.ones((h, w), np.float32)
    import cv2

    edge = discontinuities(depth)
    # distance from each pixel centre to the nearest edge pixel centre
    dist_edge = cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    if not edge.any():
        dist_edge = np.full((h, w), np.inf, np.float32)
    rows, cols = np.mgrid[0:h, 0:w]
    dist_border = np.minimum.reduce([cols + 0.5, w - cols - 0.5, rows + 0.5, h - rows - 0.5]).astype(np.float32)
    d = np.minimum(dist_edge, dist_border)
    weight = smoothstep((d - margin_px) / margin_px)
    weight[np.isinf(depth)] = 0.0
    return weight.astype(np.float32)
