"""Depth maps made by triangles (edge_weights.PixelGrid, kernels.depth_raster) held to trimesh's
float64 ray-triangle test, ray by ray: random terrains with floating boxes seen from random
perspective cameras, a wide fisheye whose rim looks behind the camera (those rays go to embree),
and cameras inside a closed room, where every triangle's plane passes beside the camera and
most triangles lie partly behind it (the gnomonic box stretched to infinity)."""

import numpy as np
import pytest

from thermal_twin.thermal_addon.bake import edge_weights as ew
from thermal_twin.thermal_addon.base.compiled import compiled_kernels
from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.camera.models import Camera

pytestmark = pytest.mark.skipif(compiled_kernels() is None, reason="numba cannot run here: embree's rays only")


def _box(lo, hi):
    """The 12 triangles of an axis-aligned box, as (vertices, faces)."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]
    return corners, np.array(faces, np.int64)


def _join(parts):
    vertices, faces, at = [], [], 0
    for v, f in parts:
        vertices.append(v)
        faces.append(f + at)
        at += len(v)
    return np.concatenate(vertices), np.concatenate(faces)


def _terrain(rng, n=16):
    x, y = np.meshgrid(np.linspace(0, 40, n), np.linspace(0, 30, n))
    z = 2.0 * np.sin(x / rng.uniform(3, 8)) * np.cos(y / rng.uniform(3, 8)) + rng.normal(0, 0.2, x.shape)
    at = np.arange(n * n).reshape(n, n)
    a, b, c, d = at[:-1, :-1].ravel(), at[:-1, 1:].ravel(), at[1:, :-1].ravel(), at[1:, 1:].ravel()
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()]), np.concatenate(
        [np.column_stack([a, b, d]), np.column_stack([a, d, c])])


def _look_at(centre, target, rng):
    """cam_from_world of a camera at centre looking at target, rolled at random about its axis."""
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(z, rng.normal(size=3))
    x /= np.linalg.norm(x)
    rotation = np.stack([x, np.cross(z, x), z])
    return Rigid3(rotation, -rotation @ centre)


def _reference(vertices, faces, camera, cam_from_world):
    """(depth, triangle) per pixel from trimesh's float64 ray-triangle test (no embree)."""
    import trimesh
    from trimesh.ray.ray_triangle import RayMeshIntersector

    rays = ew.pixel_rays(camera)
    world_from_cam = cam_from_world.inverse()
    dirs = rays @ world_from_cam.rotation.T
    origins = np.broadcast_to(world_from_cam.translation, dirs.shape)
    tri = np.full(len(dirs), -1, np.int64)
    depth = np.full(len(dirs), np.inf)
    hit_tri, ray, loc = RayMeshIntersector(trimesh.Trimesh(vertices, faces, process=False)).intersects_id(
        origins, dirs, multiple_hits=False, return_locations=True)
    tri[ray] = hit_tri
    depth[ray] = np.linalg.norm(loc - origins[ray], axis=1)
    return depth.reshape(camera.height, camera.width), tri.reshape(camera.height, camera.width)


def _compare(vertices, faces, camera, cam_from_world, rng, embree_tolerance=False):
    labels = rng.integers(0, 9, len(faces))
    rays = ew.SceneRays(vertices, faces, labels)
    assert rays._rasterise
    depth, got_labels = rays.depth_and_labels(camera, cam_from_world)
    truth, tri = _reference(vertices, faces, camera, cam_from_world)
    hit = np.isfinite(truth)
    assert np.array_equal(np.isfinite(depth), hit)
    assert np.all(got_labels[~hit] == -1)
    # float64 both ways: the same depths to rounding; a ray through an edge may take either triangle
    # (the same depth there), and embree's float32 rays, where it casts the rim's, to a millimetre
    err = np.abs(depth[hit] - truth[hit])
    assert err.max() < (2e-3 if embree_tolerance else 1e-9 * (1.0 + truth[hit].max()))
    assert (got_labels[hit] == labels[tri[hit]]).mean() > 0.995
    return hit.mean()


@pytest.mark.parametrize("seed", range(3))
def test_terrain_and_boxes_from_random_cameras(seed):
    rng = np.random.default_rng(seed)
    parts = [_terrain(rng)]
    for _ in range(6):  # floating boxes: occluders with silhouettes against the terrain and the sky
        lo = np.array([rng.uniform(5, 35), rng.uniform(5, 25), rng.uniform(1, 6)])
        parts.append(_box(lo, lo + rng.uniform(0.5, 4.0, 3)))
    vertices, faces = _join(parts)
    camera = Camera("OPENCV", 96, 72, (66.0, 67.0, 48.0, 36.0, -0.12, 0.03, 0.001, -0.002))
    for _ in range(2):
        centre = np.array([rng.uniform(-10, 50), rng.uniform(-10, 40), rng.uniform(8, 25)])
        target = np.array([rng.uniform(10, 30), rng.uniform(8, 22), 0.0])
        seen = _compare(vertices, faces, camera, _look_at(centre, target, rng), rng)
        assert seen > 0.2


@pytest.mark.parametrize("seed", range(3))
def test_a_wide_fisheye_looks_past_the_cone(seed):
    """An equidistant fisheye reaching 100 degrees off its axis at the corners: the rays outside
    GNOMONIC_CONE (some behind the camera's plane) are embree's, the others rasterised."""
    rng = np.random.default_rng(seed)
    camera = Camera("OPENCV_FISHEYE", 110, 86, (40.0, 40.0, 55.0, 43.0, 0.01, -0.002, 0.0, 0.0))
    grid = ew.pixel_grid(camera)
    assert grid.outside.size > 0.05 * 110 * 86 and len(grid.pixel) > 0.5 * 110 * 86
    vertices, faces = _join([_terrain(rng)] + [_box((-60.0, -60.0, -5.0), (100.0, 90.0, 40.0))])
    centre = np.array([rng.uniform(10, 30), rng.uniform(8, 22), rng.uniform(6, 12)])
    target = centre + np.array([rng.normal(), rng.normal(), -2.0])
    assert _compare(vertices, faces, camera, _look_at(centre, target, rng), rng, embree_tolerance=True) == 1.0


@pytest.mark.parametrize("seed", range(4))
def test_inside_a_closed_room(seed):
    """A camera inside a room (its walls, floor and ceiling as large triangles) with crates: every
    ray hits, and the walls beside the camera cross its z = 0 plane."""
    rng = np.random.default_rng(seed)
    parts = [_box((0.0, 0.0, 0.0), (12.0, 9.0, 4.0))]
    for _ in range(5):
        lo = np.array([rng.uniform(1, 9), rng.uniform(1, 6), 0.0])
        parts.append(_box(lo, lo + rng.uniform(0.4, 2.5, 3)))
    vertices, faces = _join(parts)
    camera = Camera("PINHOLE", 150, 110, (60.0, 61.0, 75.0, 55.0))  # 102 degrees across
    centre = np.array([rng.uniform(0.5, 11.5), rng.uniform(0.5, 8.5), rng.uniform(2.8, 3.5)])
    target = centre + rng.normal(size=3)
    assert _compare(vertices, faces, camera, _look_at(centre, target, rng), rng) == 1.0


def test_georeferenced_coordinates_and_the_embree_path_agree():
    """The same terrain at UTM-sized coordinates: the raster's float64 depths against embree's
    (float32 relative to the scene's corner) and trimesh's."""
    rng = np.random.default_rng(7)
    vertices, faces = _terrain(rng)
    vertices = vertices + np.array([512_345.0, 4_012_345.0, 250.0])
    camera = Camera("SIMPLE_RADIAL", 120, 90, (90.0, 60.0, 45.0, -0.05))
    cam_from_world = _look_at(np.array([512_365.0, 4_012_345.0, 275.0]), np.array([512_365.0, 4_012_360.0, 250.0]), rng)
    _compare(vertices, faces, camera, cam_from_world, rng)
    rays = ew.SceneRays(vertices, faces)
    rays._rasterise = False
    by_rays = rays.depth_map(camera, cam_from_world)
    by_triangles = ew.SceneRays(vertices, faces).depth_map(camera, cam_from_world)
    hit = np.isfinite(by_rays)
    assert np.array_equal(hit, np.isfinite(by_triangles)) and hit.mean() > 0.5
    assert np.abs(by_rays[hit] - by_triangles[hit]).max() < 2e-3
