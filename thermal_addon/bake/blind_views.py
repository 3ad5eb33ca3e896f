"""Why views saw nothing, in words that name the cause: an image that holds no finite value, a
mesh whose faces all point away from the cameras, a cloud in another frame than the cameras
(a UTM cloud with a local COLMAP model). Without these, each showed up as a symptom ("sees none
of the mesh", no point seen) that sent the user after the wrong thing."""

from __future__ import annotations

import numpy as np

from ..base.errors import InputError

FACING_MIN = 0.05  # below this share of the surface the views see facing them, a mesh is flipped
FAR_FACTOR = 20.0  # a cloud farther from the cameras than this many times their and its extent


def image_is_blank(values: np.ndarray) -> bool:
    """No finite value in a view's image (all NaN, or the survey's nodata everywhere)."""
    return not np.isfinite(values).any()


def blank_image_warning(name: str, image_name: str) -> str:
    return (f"view {name}: its image {image_name} holds no finite value (every pixel NaN or the nodata value): "
            "nothing to project from it")


def facing_fraction(vertices: np.ndarray, faces: np.ndarray, views, grid: int = 24) -> float | None:
    """The fraction of what the views see first (rays through a grid x grid of pixels of each
    (camera, cam_from_world), cast with embree) whose front, by the triangle's winding, faces the
    camera; None when no ray meets the mesh."""
    from .edge_weights import SceneRays

    rays = SceneRays(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
    normals = np.asarray(rays.mesh.face_normals)
    facing = total = 0
    for camera, cam_from_world in views:
        at = (np.arange(grid) + 0.5) / grid
        u, v = np.meshgrid(at * camera.width, at * camera.height)
        d = camera.ray_from_img(np.column_stack([u.ravel(), v.ravel()])) @ cam_from_world.rotation  # to world
        d = d[np.isfinite(d).all(axis=1)]
        if not len(d):
            continue
        ray, tri, _ = rays.first_hits(np.repeat(cam_from_world.centre[None], len(d), 0), d)
        facing += int((np.einsum("ij,ij->i", normals[tri], d[ray]) < 0).sum())
        total += len(tri)
    return facing / total if total else None


def check_mesh_faces_cameras(vertices, faces, views, path) -> None:
    """Refuse a mesh whose surfaces the cameras see face away from them (flipped normals), naming it."""
    share = facing_fraction(vertices, faces, views)
    if share is not None and share < FACING_MIN:
        raise InputError(f"the mesh's faces point away from the cameras (of the surface they see, {100 * share:.1f} % "
                         "faces them): flipped normals? Flip them (Blender: Mesh > Normals > Flip) and bake again",
                         path)


def check_cloud_near_cameras(xyz: np.ndarray, centres: np.ndarray, path) -> None:
    """Refuse a cloud that lies far beyond the cameras' reach (another frame: a UTM or georeferenced
    cloud with a local COLMAP model), saying how far."""
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    c_lo, c_hi = centres.min(axis=0), centres.max(axis=0)
    gap = float(np.linalg.norm(np.maximum(0.0, np.maximum(lo - c_hi, c_lo - hi))))  # between the two boxes
    extent = max(float(np.linalg.norm(hi - lo)), float(np.linalg.norm(c_hi - c_lo)), 1e-9)
    if gap > FAR_FACTOR * extent:
        raise InputError(f"the cloud lies {gap:,.0f} units ({gap / 1000:,.1f} km if in metres) from the cameras, "
                         f"{gap / extent:,.0f} times the size of the survey: it is in another frame than the COLMAP "
                         "model (a UTM cloud with a local model?). Give the cloud in the model's frame", path)
