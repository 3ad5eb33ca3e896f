"""A view's edge weights (bake/edge_weights.py): the compiled passes give the numpy passes' weights
on random depth maps, both give the analytic ramp beside a straight depth step, and the depth map
and its component labels are trimesh's ray-triangle tests' on random terrains."""

import numpy as np
import pytest

from thermal_twin.thermal_addon.bake import edge_weights as ew
from thermal_twin.thermal_addon.base.compiled import compiled_kernels
from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.camera.models import Camera

needs_numba = pytest.mark.skipif(compiled_kernels() is None, reason="numba cannot run here: numpy passes only")


def _random_depths(rng, h, w, dtype):
    """Planes at random depths in random rectangles, holes of misses (inf), and noise; labels per
    rectangle with some unlabelled (-1) pixels."""
    depth = np.full((h, w), 10.0)
    labels = np.zeros((h, w), np.int64)
    for _ in range(rng.integers(3, 12)):
        r0, c0 = rng.integers(0, h - 5), rng.integers(0, w - 5)
        r1, c1 = r0 + rng.integers(2, h // 2), c0 + rng.integers(2, w // 2)
        depth[r0:r1, c0:c1] = rng.uniform(2.0, 20.0)
        labels[r0:r1, c0:c1] = rng.integers(-1, 5)
    depth *= 1.0 + rng.normal(0.0, 0.004, depth.shape)  # some neighbours straddle the 3 % jump
    depth[rng.random((h, w)) < 0.01] = np.inf
    depth[: rng.integers(0, 20)] = np.inf  # sky at the top
    return depth.astype(dtype), labels


@needs_numba
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_compiled_weights_are_the_numpy_passes(seed, dtype):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(40, 300)), int(rng.integers(40, 300))
    depth, labels = _random_depths(rng, h, w, dtype)
    for margin, component in ((2.0, 0.5), (0.0, 0.5), (1.3, 0.0), (2.0, 1.7), (0.7, 0.3), (4.5, 0.5)):
        for lab in (labels, None):
            fast = ew.weight_image(depth, margin, lab, component)
            slow = ew.weights_numpy(depth, margin, lab, component)
            assert fast.dtype == slow.dtype == np.float32 and fast.shape == (h, w)
            assert np.abs(fast - slow).max() <= 1e-6, (margin, component, lab is None)
    all_ones = ew.weight_image(np.full((30, 40), 5.0, dtype), 0.0, None, 0.0)
    assert np.all(all_ones == 1.0)
    # a margin beyond the compiled passes' reach (weight_image takes the numpy passes there): the
    # compiled passes still give the same weights
    wide = ew.EDGE_RAMP_REACH / 2 + 0.75
    fast = ew._weights_compiled(compiled_kernels(), depth, wide, labels, 0.5)
    assert np.abs(fast - ew.weights_numpy(depth, wide, labels, 0.5)).max() <= 1e-6


@pytest.mark.parametrize("compiled", [True, False])
def test_the_ramp_beside_a_straight_depth_step(compiled):
    """A wall at 5 m left of column 120, another at 9 m right of it: the step's pixels are columns
    119 and 120, and a pixel's weight is smoothstep((d - m) / m) of its distance d to the nearer of
    them or to the frame's border."""
    if compiled and compiled_kernels() is None:
        pytest.skip("numba cannot run here")
    h, w, m = 200, 260, 2.5
    depth = np.where(np.arange(w) < 120, 5.0, 9.0)[None, :].repeat(h, axis=0)
    labels = np.where(np.arange(w) < 200, 1, 2)[None, :].repeat(h, axis=0)  # a component edge at 199 | 200
    weights = (ew.weight_image if compiled else ew.weights_numpy)(depth, m, labels, 0.5)
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    d = np.minimum(np.abs(cols - 119), np.abs(cols - 120)).astype(float)
    d = np.minimum.reduce([d, cols + 0.5, w - cols - 0.5, rows + 0.5, h - rows - 0.5])
    x = np.clip((d - m) / m, 0.0, 1.0)
    truth = x * x * (3 - 2 * x)
    truth[:, 199:201] = 0.0  # the component edge's two columns, half a pixel each side: only them
    assert np.abs(weights - truth).max() < 1e-6


def _terrain(rng):
    nx, ny = 61, 41
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    z = 3.0 * np.sin(x / rng.uniform(4, 9)) * np.cos(y / rng.uniform(4, 9)) + rng.normal(0, 0.3, x.shape)
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    at = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = at[:-1, :-1].ravel(), at[:-1, 1:].ravel(), at[1:, :-1].ravel(), at[1:, 1:].ravel()
    return vertices, np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])


@pytest.mark.parametrize("seed", range(3))
def test_depth_and_labels_are_the_ray_triangle_tests(seed):
    """embree's depth map and the labels of its hits against trimesh's ray-triangle test, a camera
    looking down at a random terrain, tilted so that part of its frame sees no surface."""
    rng = np.random.default_rng(seed)
    vertices, faces = _terrain(rng)
    labels = rng.integers(0, 7, len(faces))
    fast, slow = _ray_pair(vertices, faces, labels)
    camera = Camera("OPENCV", 160, 120, (120.0, 121.0, 80.0, 60.0, -0.1, 0.02, 0.001, -0.001))
    angle = rng.uniform(0.3, 0.5)  # about x: the top of the frame looks over the terrain's edge
    c, s = np.cos(angle), np.sin(angle)
    down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # looking along -z
    rotation = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]]) @ down
    centre = np.array([rng.uniform(25, 35), rng.uniform(12, 20), 25.0])
    cam_from_world = Rigid3(rotation, -rotation @ centre)
    depth_f, labels_f = fast.depth_and_labels(camera, cam_from_world)
    depth_s, labels_s = slow.depth_and_labels(camera, cam_from_world)
    hit = np.isfinite(depth_s)
    assert 0.2 < hit.mean() < 0.95  # both hits and misses in the frame
    assert np.array_equal(np.isfinite(depth_f), hit)
    assert np.abs(depth_f[hit] - depth_s[hit]).max() < 2e-3  # float32 rays against float64
    assert np.all(labels_f[~hit] == -1) and np.all(labels_s[~hit] == -1)
    assert (labels_f[hit] == labels_s[hit]).mean() > 0.995  # a ray through a shared edge may take either


def _ray_pair(vertices, faces, labels):
    fast, slow = ew.SceneRays(vertices, faces, labels), ew.SceneRays(vertices, faces, labels)
    assert fast._embree is not None
    slow._embree = None  # trimesh's path
    fast._rasterise = slow._rasterise = False  # rays both ways (the maps by triangles: test_depth_raster.py)
    return fast, slow
