"""The projection engine's compiled loops (kernels.py, numba) against its numpy passes: the
same texels seen, the same values and cosines, on a wall behind an occluding box, through a
distorted pinhole (the field's box culls) and a fisheye (no box), whose camera models the loop
applies itself, and a FOV camera, whose model pycolmap applies between two loops."""

import numpy as np
import pytest

from thermal_twin.thermal_addon.bake import projection
from thermal_twin.thermal_addon.bake.edge_weights import SceneRays
from thermal_twin.thermal_addon.base.compiled import kernels_in_use
from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.camera.models import Camera


def _scene():
    """A wall (y = 5, facing -y) and a box in front of it, as triangles, and texels on both."""
    import trimesh

    wall = trimesh.creation.box(extents=(8.0, 0.2, 4.0), transform=trimesh.transformations.translation_matrix(
        (0.0, 5.1, 2.0)))
    box = trimesh.creation.box(extents=(1.5, 1.0, 1.5), transform=trimesh.transformations.translation_matrix(
        (0.3, 3.0, 1.6)))
    mesh = trimesh.util.concatenate([wall, box])
    points, faces = trimesh.sample.sample_surface_even(mesh, 60000, seed=3)
    return mesh, np.asarray(points), mesh.face_normals[faces]


def _view(camera):
    centre = np.array([0.2, -3.0, 2.1])
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # looks along +y, z up
    tilt = np.radians(4.0)
    rotation = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]]) @ rotation
    pose = Rigid3(rotation, -rotation @ centre)
    rng = np.random.default_rng(5)
    values = rng.normal(20.0, 3.0, (camera.height, camera.width))
    values[:10, :20] = np.nan  # no sensor data there
    weights = rng.uniform(0.0, 1.0, values.shape)
    return pose, projection.prepared_image(values, weights)


@pytest.mark.parametrize("camera", [
    Camera("OPENCV", 160, 120, (120.0, 121.0, 80.5, 59.5, -0.25, 0.06, 0.001, -0.002)),
    Camera("OPENCV_FISHEYE", 160, 120, (60.0, 60.0, 80.0, 60.0, 0.05, -0.01, 0.002, 0.0)),
    Camera("FOV", 160, 120, (120.0, 121.0, 80.5, 59.5, 0.4)),  # a model the loop leaves to pycolmap
], ids=["opencv", "fisheye", "fov"])
def test_compiled_loops_equal_the_numpy_passes(camera, monkeypatch):
    kernels = projection.compiled_kernels()
    assert kernels is not None, "numba is a requirement (requirements.txt, the extension's wheels)"
    assert kernels_in_use().startswith("numba ")
    mesh, points, normals = _scene()
    rays = SceneRays(mesh.vertices, mesh.faces)
    pose, prepared = _view(camera)
    depth = rays.depth_map(camera, pose)
    texels = projection.texel_rows(points, normals)
    field = projection.CameraField.of(camera)
    subset = np.flatnonzero(np.random.default_rng(1).uniform(size=len(points)) < 0.7)
    for rows in (None, subset):
        fast = projection.project_rows(camera, pose, texels, prepared, depth, rays.first_hit_distance,
                                       rows=rows, field=field)
        monkeypatch.setattr(projection, "compiled_kernels", lambda: None)
        slow = projection.project_rows(camera, pose, texels, prepared, depth, rays.first_hit_distance,
                                       rows=rows, field=field)
        monkeypatch.undo()
        assert np.array_equal(fast[0], slow[0])
        # the numpy passes blend the float32 image in float32 (as Blender does), the loops in float64
        assert np.allclose(fast[1], slow[1], rtol=1e-5, atol=1e-5)
        assert np.max(np.abs(fast[2] - slow[2])) < 1e-12
    # the scene does what it is for: the box hides part of the wall, and the frame cuts the rest
    on_wall = points[fast[0], 1] > 4.9
    assert 2000 < on_wall.sum() and (~on_wall).sum() > 500
    xy = camera.img_from_cam(pose.apply(points[subset]))
    in_frame = subset[(xy[:, 0] >= 0) & (xy[:, 0] <= camera.width) & (xy[:, 1] >= 0) & (xy[:, 1] <= camera.height)
                      & np.isclose(points[subset, 1], 5.0)]  # the wall's front, in the frame
    hidden = np.setdiff1d(in_frame, fast[0])
    assert len(hidden) > 300  # behind the box (and under the image's no-data corner)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])  # Cycles' read-back, the engine's blend
def test_compiled_decode_equals_the_numpy_passes(dtype, monkeypatch):
    """kernels.decode against decode_samples' numpy passes: samples unlit (B = 0), grazing, on an
    edge (G < MIN_WEIGHT * B, and exactly at it) and used; the same record, mask and samples, bit
    for bit, in the pixels' own type."""
    from types import SimpleNamespace

    rng = np.random.default_rng(9)
    n, m = 5000, 3000
    rows = np.sort(rng.choice(n, m, replace=False))
    b = rng.choice([0.0, 0.5, 1.0], m)
    g = b * rng.choice([0.0, projection.MIN_WEIGHT, 0.3, 1.0], m)
    px = np.column_stack([g * rng.normal(20, 3, m), g, b]).astype(dtype)
    cos = rng.uniform(0.0, 1.0, m)
    view = SimpleNamespace(name="v")
    positions, normals = np.zeros((n, 3)), np.zeros((n, 3))
    assert kernels_in_use() != "numpy"
    compiled = projection.decode_samples(view, px, positions, normals, 0.2, rows, cos)
    monkeypatch.setattr(projection, "compiled_kernels", lambda: None)
    plain = projection.decode_samples(view, px, positions, normals, 0.2, rows, cos)
    assert compiled[0] == plain[0]
    rejected = plain[0].rejected
    assert min(rejected["grazing"], rejected["edge_or_border"], plain[0].used_texels) > 100
    for a, p in zip(compiled[1:], plain[1:]):
        assert a.dtype == p.dtype and np.array_equal(a, p)


def test_numba_that_cannot_compile_falls_back_to_numpy(monkeypatch):
    """numba imports but its probe loop fails (as where llvmlite has no JIT for the CPU): the
    process runs the numpy passes and says so, instead of the first bake failing in numba."""
    from thermal_twin.thermal_addon.base import compiled, kernels

    def broken(out):
        raise RuntimeError("LLVM ERROR: no JIT for this target")

    monkeypatch.setattr(kernels, "probe", broken)
    compiled.compiled_kernels.cache_clear()
    try:
        assert compiled.compiled_kernels() is None and compiled.kernels_in_use() == "numpy"
    finally:
        compiled.compiled_kernels.cache_clear()
    monkeypatch.undo()
    assert compiled.kernels_in_use().startswith("numba ")


def test_the_padded_image_is_the_numpy_passes_from_blenders_rows():
    """The bake reads a projector's image as Blender holds it (RGBA, rows bottom-up) through a view,
    and pads it beside the depth map in one compiled pass: the same values as _with_depth's copy
    of a top-down image (copies only, so equal exactly), inf beyond the frame."""
    kernels = projection.compiled_kernels()
    rng = np.random.default_rng(4)
    h, w = 37, 53
    top_down = rng.uniform(0.0, 2.0, (h, w, 3)).astype(np.float32)
    depth = rng.uniform(1.0, 9.0, (h, w))
    depth[rng.uniform(size=(h, w)) < 0.1] = np.inf
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = top_down
    blender = rgba[::-1].ravel()  # Blender's order: the bottom row first
    view = projection.prepared_from_blender(blender, w, h)
    assert np.array_equal(view, top_down)
    out = np.full(((h + 2) * (w + 2), 4), -7.0, np.float32)
    kernels.pad_with_depth(view, depth, out)
    assert np.array_equal(out, projection._with_depth(top_down, depth))
    padded = out.reshape(h + 2, w + 2, 4)
    assert np.all(padded[0, :, 3] == np.inf) and np.all(padded[:, -1, :3] == 0)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_projectors_pixels_in_one_pass_are_the_numpy_passes(dtype):
    """prepared_rgba's compiled pass against numpy's passes on random views with NaN and inf
    values and weights of either precision: the same float32 numbers (the products are made in
    the values' precision both ways), rows bottom-up, and read back through
    prepared_from_blender they are prepared_image's top-down R, G, B."""
    rng = np.random.default_rng(12)
    for _ in range(5):
        h, w = (int(n) for n in rng.integers(1, 90, 2))
        values = rng.uniform(-40.0, 12000.0, (h, w)).astype(dtype)
        values[rng.uniform(size=(h, w)) < 0.1] = np.nan
        values[rng.uniform(size=(h, w)) < 0.02] = np.inf
        weights = rng.uniform(0.0, 1.0, (h, w)).astype(rng.choice([np.float32, np.float64]))
        weights[rng.uniform(size=(h, w)) < 0.2] = 0.0
        compiled = projection.prepared_rgba(values, weights)
        numpy_passes = projection.prepared_rgba(values, weights, compiled=False)
        assert compiled.dtype == numpy_passes.dtype == np.float32 and compiled.flags.c_contiguous
        assert np.array_equal(compiled, numpy_passes)
        view = projection.prepared_from_blender(compiled.ravel(), w, h)
        assert np.array_equal(view, projection.prepared_image(values, weights))
        finite = np.isfinite(values)
        assert np.array_equal(compiled[::-1][..., 3][finite], values[finite].astype(np.float32))
        assert np.all(compiled[::-1][..., 3][~finite] == 0)
        reused = projection.prepared_rgba(values, weights, reuse=True)  # one buffer from view to view
        assert np.array_equal(reused, numpy_passes) and reused.shape == (h, w, 4)
        flipped, flipped_w = values[::-1].copy(), weights[::-1].copy()
        again = projection.prepared_rgba(flipped, flipped_w, reuse=True)
        assert np.shares_memory(again, projection._SCRATCH["prepared_rgba"])
        assert np.array_equal(again, projection.prepared_rgba(flipped, flipped_w, compiled=False))
