"""[bake] resolution = "auto": a texel about one image pixel on the surface, checked on the real
survey against the nadir ground sampling distance (height over the ground / focal length)."""

import numpy as np
import pycolmap
import pytest
from conftest import dataset, real_survey

from thermal_twin.thermal_addon.bake.texel_size import memory_cap
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.survey.schema import load_survey


def _survey(folder, resolution):
    return real_survey(folder, f"resolution = {resolution}")


def test_auto_resolution_gives_a_texel_of_one_ground_pixel(tmp_path):
    from thermal_twin.thermal_addon.app.bake_run import resolved_survey

    survey, texels = resolved_survey(load_survey(_survey(tmp_path, '"auto"')))
    n = survey.bake.resolution
    assert isinstance(n, int) and n % 16 == 0 and texels["resolution"] == n
    # the truth, from the model alone: each camera's height over the ground plane (a plane fitted
    # to the terrain's vertices) over its focal length, the median over the views
    from test_ortho import _obj

    v, f, vt = _obj(tmp_path / "terrain.obj")  # each face corner's position and UV
    vertices, uv = v[f[:, :, 0]].reshape(-1, 3), vt[f[:, :, 1]].reshape(-1, 2)
    centre = v.mean(axis=0)
    normal = np.linalg.svd(v - centre)[2][2]
    model = pycolmap.Reconstruction(str(dataset("dji_m2ea_nadir", "colmap_sparse")))
    gsd = np.median([abs((im.projection_center() - centre) @ normal) / model.cameras[im.camera_id].params[0]
                     for im in model.images.values()])
    # the texel's sides on the ground: the affine map from UV to the terrain, fitted to its vertices
    design = np.column_stack([uv, np.ones(len(uv))])
    affine, *_ = np.linalg.lstsq(design, vertices, rcond=None)
    sides = np.linalg.norm(affine[:2], axis=1) / n
    assert 1 / 1.5 < sides.max() / gsd < 1.5, (sides, gsd)
    print(f"texel {sides} in the plane, nadir GSD {gsd:.5f}, footprint {texels['pixel_footprint']:.5f}")
    # the report's texel is measured on the faces themselves: the relief makes them longer on the
    # surface than in the plane (measured: 0.00891 against 0.00825 in the plane)
    assert sides.max() <= texels["texel"] < 1.15 * sides.max()
    assert texels["pixel_footprint"] == pytest.approx(gsd, rel=0.2)
    assert "against a pixel footprint" in texels["note"]


def test_auto_resolution_is_capped_by_memory_and_a_bad_value_refused(tmp_path):
    assert memory_cap(16 << 30) == 4464  # sqrt(0.25 x 16 GB / 0.2 GB per megatexel) = 4472, to 16s
    assert memory_cap(1 << 30) == 1104
    bad = tmp_path / "bad"
    bad.mkdir()
    with pytest.raises(InputError, match="resolution must be a number .* or 'auto', got 'big'"):
        load_survey(_survey(bad, '"big"'))


def test_uv_scale_of_a_known_square_and_of_meshes_it_cannot_use():
    from thermal_twin.thermal_addon.bake.texel_size import ASSUMED_UNWRAP_FILL, uv_scale

    # a 4 x 2 rectangle mapped onto the whole unit square: a 1x1 texture's texel is 4 x 2
    tri = np.array([[[0, 0, 0], [4, 0, 0], [4, 2, 0]], [[0, 0, 0], [4, 2, 0], [0, 2, 0]]], float)
    uv = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    longer, shorter, note = uv_scale(tri, uv)
    assert (longer, shorter, note) == (pytest.approx(4.0), pytest.approx(2.0), "")
    longer, shorter, note = uv_scale(tri, None)  # no UVs yet: Blender's unwrap fills an assumed share
    assert longer == shorter == pytest.approx(np.sqrt(8.0 / ASSUMED_UNWRAP_FILL)) and "no UVs" in note
    with pytest.raises(InputError, match="UVs are degenerate"):
        uv_scale(tri, np.zeros_like(uv))


def test_auto_resolution_without_a_view_that_sees_the_mesh_is_refused():
    from thermal_twin.thermal_addon.bake.edge_weights import SceneRays
    from thermal_twin.thermal_addon.bake.texel_size import auto_resolution
    from thermal_twin.thermal_addon.base.conventions import Rigid3
    from thermal_twin.thermal_addon.camera.models import Camera

    tri = np.array([[[0, 0, 0], [4, 0, 0], [4, 2, 0]]], float)
    uv = np.array([[[0, 0], [1, 0], [1, 1]]], float)

    class View:  # looking along +z from z = 10, away from the mesh at z = 0
        camera = Camera("PINHOLE", 64, 48, (50.0, 50.0, 32.0, 24.0))
        thermal_from_world = Rigid3(np.eye(3), np.array([0.0, 0.0, -10.0]))

    with pytest.raises(InputError, match="no view sees the mesh"):
        auto_resolution([View()], tri, uv, SceneRays(tri.reshape(-1, 3), np.arange(3).reshape(1, 3)))
