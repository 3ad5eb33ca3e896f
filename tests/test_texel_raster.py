"""The bake's texels rasterised from the UV layout (texel_raster.py) against Cycles' POSITION,
NORMAL and component bakes of the same meshes: Cycles is the reference."""

import numpy as np
import pytest
from conftest import ROOT, tiny_survey_copy

pytestmark = pytest.mark.blender

F32 = np.finfo(np.float32).eps


def _both(survey_file, resolution):
    import bpy

    from thermal_twin.thermal_addon.app import survey_scene
    from thermal_twin.thermal_addon.scene.bake import bake_texel_geometry, rasterised_geometry
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(survey_file).with_bake(resolution=resolution)
    scene_data = survey_scene.build_scene(survey, slice(0, 1))
    raster = rasterised_geometry(scene_data.target, resolution)
    assert raster is not None, "numba is in the venv: the texels must be rasterised"
    cycles = bake_texel_geometry(bpy.context.scene, scene_data.target, resolution, cycles=True)
    return scene_data, raster, cycles


def _sample_points_near_an_edge(scene_data, flat, resolution):
    """Per texel (flat index), the smallest distance in texels from its sample point (+0.501,
    +0.502) to an edge of a UV triangle holding it, by brute force over every triangle."""
    from thermal_twin.thermal_addon.scene.mesh_arrays import triangle_uvs

    uv = triangle_uvs(scene_data.target, scene_data.target.data.uv_layers.active.name) * resolution
    out = []
    for t in flat:
        p = np.array([t % resolution + 0.501, t // resolution + 0.502])
        a, b, c = uv[:, 0], uv[:, 1], uv[:, 2]
        dist = []
        for p0, p1 in ((a, b), (b, c), (c, a)):
            d = p1 - p0
            cross = d[:, 0] * (p[1] - p0[:, 1]) - d[:, 1] * (p[0] - p0[:, 0])
            dist.append(cross / np.linalg.norm(d, axis=1))
        dist = np.stack(dist, 1)
        holds = np.all(dist >= -1e-9, 1) | np.all(dist <= 1e-9, 1)
        out.append(np.abs(dist[holds]).min())
    return np.array(out)


def test_the_tiny_cube_rasterises_as_cycles_bakes_it(blender, tmp_path):
    scene_data, raster, cycles = _both(tiny_survey_copy(tmp_path), 256)
    np.testing.assert_array_equal(raster.covered, cycles.covered)  # the same texels, one for one
    assert len(raster.covered) == 49054
    extent = np.abs(cycles.positions).max()
    # float32 rounding: Cycles computes in float32, this in float64
    assert np.abs(raster.positions - cycles.positions).max() <= 4 * F32 * extent
    # the NORMAL pass stores n / 2 + 0.5 + 1e-5 (Blender's normal_compress): a 2e-5 bias per channel
    assert np.linalg.norm(raster.normals - cycles.normals, axis=1).max() < 5e-5
    np.testing.assert_array_equal(raster.component, cycles.component)


def test_the_facade_rasterises_as_cycles_bakes_it(blender):
    res = 1024
    scene_data, raster, cycles = _both(ROOT / "sample_scenes" / "facade" / "survey.toml", res)
    np.testing.assert_array_equal(raster.covered, cycles.covered)
    assert len(raster.covered) == 577010  # the figure the README's tables quote
    np.testing.assert_array_equal(raster.component, cycles.component)
    assert np.linalg.norm(raster.normals - cycles.normals, axis=1).max() < 5e-5
    diff = np.abs(raster.positions - cycles.positions).max(axis=1)
    extent = np.abs(cycles.positions).max()  # 14 m: float32 steps of 1e-6
    assert np.percentile(diff, 99.9) <= 8 * F32 * extent
    assert np.mean(diff > 1e-4) < 1e-5  # 4 of 577,010 here
    # Those few: sample points within 1/1000 texel of a sliver triangle's edge (float32 UVs round by
    # 6e-5 texels here), where Cycles' float32 barycentric coordinates (stepped along the scan
    # line) put the point millimetres off
    far = np.flatnonzero(diff > 1e-4)
    assert diff.max() < 0.01
    assert np.all(_sample_points_near_an_edge(scene_data, raster.covered[far], res) < 1e-3)


def test_a_smooth_mirrored_sphere_rasterises_as_cycles_bakes_it(blender):
    """Interpolated corner normals, a rotation, a scale and a mirror (the normal matrix, the winding).
    The scale is uniform: the reference's own path (Blender's world-to-object normal, then
    _geometry's inverse transpose back) is exact only for those."""
    import bpy

    from thermal_twin.thermal_addon.scene.bake import bake_texel_geometry, rasterised_geometry

    bpy.ops.mesh.primitive_uv_sphere_add(segments=24, ring_count=12, location=(1.0, -2.0, 0.5))
    sphere = bpy.context.object
    bpy.ops.object.shade_smooth()
    sphere.rotation_euler = (0.3, -0.7, 1.1)
    sphere.scale = (1.3, -1.3, 1.3)
    bpy.context.view_layer.update()
    res = 128
    raster = rasterised_geometry(sphere, res)
    cycles = bake_texel_geometry(bpy.context.scene, sphere, res, cycles=True)
    np.testing.assert_array_equal(raster.covered, cycles.covered)
    assert len(raster.covered) > 0.3 * res * res
    assert np.abs(raster.positions - cycles.positions).max() <= 8 * F32 * np.abs(cycles.positions).max()
    # smooth normals: the interpolation and renormalisation agree to Cycles' float32 and encoding bias
    assert np.linalg.norm(raster.normals - cycles.normals, axis=1).max() < 1e-4
