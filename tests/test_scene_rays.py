"""SceneRays.first_hits (validate's rendering of a twin into a held-out view, the orthomosaic, the
texel size): embree's own first hit and barycentric coordinates, held to trimesh's ray-triangle
test on random terrains, in local and in georeferenced (UTM-sized) coordinates."""

import numpy as np
import pytest

from thermal_twin.thermal_addon.bake.edge_weights import SceneRays


def _terrain(rng, offset):
    """A random heightfield of 60 x 40 cells (1 m), two triangles a cell, shifted by offset."""
    nx, ny = 61, 41
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    z = 3.0 * np.sin(x / rng.uniform(4, 9)) * np.cos(y / rng.uniform(4, 9)) + rng.normal(0, 0.3, x.shape)
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()]) + offset
    at = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = at[:-1, :-1].ravel(), at[:-1, 1:].ravel(), at[1:, :-1].ravel(), at[1:, 1:].ravel()
    return vertices, np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (512_345.0, 4_012_345.0, 250.0)])
def test_embrees_first_hits_are_the_ray_triangle_tests(seed, offset):
    rng = np.random.default_rng(seed)
    vertices, faces = _terrain(rng, np.asarray(offset))
    fast = SceneRays(vertices, faces)
    slow = SceneRays(vertices, faces)
    assert fast._embree is not None
    slow._embree = None  # trimesh's path
    n = 20_000
    origins = np.asarray(offset) + np.column_stack([rng.uniform(10, 50, n), rng.uniform(10, 30, n),
                                                    np.full(n, 40.0)])
    directions = np.column_stack([rng.normal(0, 0.4, n), rng.normal(0, 0.4, n), -np.ones(n)])
    directions[: n // 10, 2] = 1.0  # looking up: no hit
    ray_f, tri_f, bary_f = fast.first_hits(origins, directions)
    ray_s, tri_s, bary_s = slow.first_hits(origins, directions)
    assert np.array_equal(np.sort(ray_f), np.sort(ray_s)) and len(ray_f) > 0.5 * n
    order_f, order_s = np.argsort(ray_f), np.argsort(ray_s)
    same = tri_f[order_f] == tri_s[order_s]
    assert same.mean() > 0.999  # a ray through a shared edge may take either triangle
    # the hit points agree (float32 rays against float64: well under a millimetre here)
    tris = vertices[faces]
    hit_f = np.einsum("ij,ijk->ik", bary_f[order_f], tris[tri_f[order_f]])
    hit_s = np.einsum("ij,ijk->ik", bary_s[order_s], tris[tri_s[order_s]])
    assert np.abs(hit_f - hit_s).max() < 2e-3
    assert np.allclose(bary_f.sum(axis=1), 1.0) and bary_f.min() > -1e-4
