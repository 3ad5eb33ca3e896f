"""CameraLight bake on the tiny scene: pixel-ID images give the sharpest test of model, pose and
conventions together (nearest lookup: each texel must read the index of the pixel its centre hits)."""

import numpy as np
import pytest
from conftest import ROOT

from sample_scenes.reference import near_edge, reference_view, texel_truth
from sample_scenes.tiny import generate as tiny

pytestmark = pytest.mark.blender


def bake_tiny(variant, survey_name, on_view=None):
    import bpy

    from thermal_twin.thermal_addon import pipeline
    from thermal_twin.thermal_addon.survey import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "tiny" / variant / survey_name)
    bpy.ops.wm.read_homefile(use_empty=True)
    scene_data = pipeline.build_scene(survey, progress=None)
    return survey, scene_data, pipeline.bake_survey(scene_data, on_view=on_view)


@pytest.mark.parametrize("variant", ["pinhole", "fisheye"])
def test_pixel_id_bake_matches_independent_reference(blender, variant):
    per_view = {}
    survey, scene_data, result = bake_tiny(
        variant, "survey_pixel_id.toml",
        on_view=lambda view, seen, idx, value, weight: per_view.__setitem__(view.name, (seen.copy(), idx, value)))
    res = survey.bake.resolution
    ref = texel_truth(tiny, res)
    # the baker's coverage is the generator's chart coverage
    on_flat = ref["on"].ravel()
    assert np.array_equal(np.sort(result.covered), np.flatnonzero(on_flat))
    total = exact = within_one = 0
    for view, _ in scene_data.views:
        seen_cov, idx, value = per_view[view.name]
        ref_seen, ref_px = reference_view(ref, view, survey.bake.max_incidence_deg)
        baked_seen = np.zeros(res * res, bool)
        baked_seen[result.covered[seen_cov]] = True
        edge = near_edge(ref_seen.reshape(res, res), ref["on"]).ravel()
        disagree = (baked_seen != ref_seen) & on_flat
        assert not (disagree & ~edge).any(), f"{view.name}: seen masks differ away from visibility edges"
        texels = result.covered[idx]
        both = ref_seen[texels]
        w = view.camera.width
        px = ref_px[texels[both]]
        expected = np.floor(px[:, 1]) * w + np.floor(px[:, 0])
        got = np.rint(value[both])
        total += both.sum()
        exact += int((got == expected).sum())
        dcol = np.abs(np.mod(got, w) - np.mod(expected, w))
        drow = np.abs(np.floor_divide(got, w) - np.floor_divide(expected, w))
        within_one += int(((dcol <= 1) & (drow <= 1)).sum())
    assert total > 10000
    assert exact / total >= 0.995
    assert within_one == total


def test_temperature_bake_on_tiny_scene(blender):
    survey, scene_data, result = bake_tiny("pinhole", "survey.toml")
    ref = texel_truth(tiny, survey.bake.resolution)
    fused = result.fusion.result("mean")
    t = result.texture(fused.value)
    seen = np.isfinite(t)
    interior = ref["interior"] & seen
    err = (t - ref["truth"])[interior]
    # bilinear lookup of a field linear in 3D, projected: errors well below 0.05 C
    assert interior.sum() > 20000
    assert np.sqrt(np.mean(err**2)) < 0.05
