"""CameraLight bake on the tiny scene: pixel-ID images give the sharpest test of model, pose and
conventions together (nearest lookup: each texel must read the index of the pixel its centre hits)."""

import numpy as np
import pytest
from conftest import ROOT

from sample_scenes.reference import near_edge, reference_view, texel_truth
from sample_scenes.tiny import generate as tiny

pytestmark = pytest.mark.blender


def bake_tiny(variant, survey_name, on_view=None, engine="cameralight"):
    import bpy

    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "tiny" / variant / survey_name).with_bake(engine=engine)
    bpy.ops.wm.read_homefile(use_empty=True)
    scene_data = survey_scene.build_scene(survey, progress=None)
    return survey, scene_data, bake_run.bake_survey(scene_data, on_view=on_view)


@pytest.mark.parametrize("engine", ["cameralight", "projection"])
@pytest.mark.parametrize("variant", ["pinhole", "fisheye"])
def test_pixel_id_bake_matches_independent_reference(blender, variant, engine):
    per_view = {}
    survey, scene_data, result = bake_tiny(
        variant, "survey_pixel_id.toml",
        on_view=lambda view, seen, idx, value, weight, cos: per_view.__setitem__(view.name, (seen.copy(), idx, value)),
        engine=engine)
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


@pytest.mark.parametrize("engine", ["cameralight", "projection"])
def test_temperature_bake_on_tiny_scene(blender, engine):
    survey, scene_data, result = bake_tiny("pinhole", "survey.toml", engine=engine)
    ref = texel_truth(tiny, survey.bake.resolution)
    fused = result.fusion.result("mean")
    t = result.texture(fused.value)
    seen = np.isfinite(t)
    interior = ref["interior"] & seen
    err = (t - ref["truth"])[interior]
    # bilinear lookup of a field linear in 3D, projected: errors well below 0.05 C
    assert interior.sum() > 20000
    assert np.sqrt(np.mean(err**2)) < 0.05


def test_spatial_chunks_change_nothing_but_the_work(blender):
    """Baking per view only the chunks whose box can reach the image gives the same texture."""
    import bpy

    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey_pixel_id.toml")
    results = {}
    for chunks in (1, 12):
        bpy.ops.wm.read_homefile(use_empty=True)
        scene_data = survey_scene.build_scene(survey.with_bake(chunks=chunks), progress=None)
        results[chunks] = bake_run.bake_survey(scene_data)
    whole, split = results[1], results[12]
    assert np.array_equal(whole.covered, split.covered)  # the UV rasterisation: one code path
    # Chunks are other objects to Cycles (another BVH), so on some CPU a texel centre that lies on
    # a pixel edge to the last bit may fall on the other side: allow that for 0.1 % of texels.
    # (Here every texel agrees; the same-machine guarantees are the resume and shard tests.)
    for mode in ("mean", "min"):
        a, b = whole.fusion.result(mode), split.fusion.result(mode)
        assert np.mean(a.count != b.count) <= 1e-3
        same = (a.value == b.value) | (np.isnan(a.value) & np.isnan(b.value))
        assert np.mean(~same) <= 1e-3
    assert all(r.chunks_baked == 1 for r in whole.views)
    assert max(r.chunks_baked for r in split.views) > 1
    assert not [o for o in bpy.data.objects if o.name.startswith("Thermal Chunk")]  # all cleaned up


def test_chunk_culling_is_conservative():
    from thermal_twin.thermal_addon.bake.pairing import ThermalView
    from thermal_twin.thermal_addon.base.conventions import Rigid3
    from thermal_twin.thermal_addon.camera.models import Camera
    from thermal_twin.thermal_addon.scene.chunks import chunk_in_view, image_extent

    cam = Camera("OPENCV", 640, 512, (500.0, 500.0, 320.0, 256.0, -0.2, 0.05, 0.0, 0.0))
    view = ThermalView(0, "v", None, cam, Rigid3.identity(), "v", 0)
    extent = image_extent(cam)

    def box(centre, half=0.5):
        c = np.asarray(centre, float)
        return np.array([c + [x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)])

    assert chunk_in_view(box((0, 0, 5)), view, extent)  # straight ahead
    assert not chunk_in_view(box((0, 0, -5)), view, extent)  # behind
    assert not chunk_in_view(box((20, 0, 5)), view, extent)  # far right of the frame
    assert chunk_in_view(box((0, 0, 0.2)), view, extent)  # straddles the camera plane
    # a box just inside the image's corner (distorted border) is kept
    corner_ray = cam.ray_from_img([[5.0, 5.0]])[0]
    assert chunk_in_view(box(corner_ray * 10, half=0.05), view, extent)


def test_harmonisation_recovers_view_drift(blender, tmp_path):
    """Two views of the tiny survey drift by +1.0 C and -0.5 C; the offsets come back and the
    fused texture loses the bias that a plain mean keeps."""
    import shutil

    import bpy
    import cv2

    from sample_scenes.reference import texel_truth
    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    src = ROOT / "sample_scenes" / "tiny" / "pinhole"
    work = tmp_path / "pinhole"
    shutil.copytree(src, work)
    drift = {"view_03": 1.0, "view_06": -0.5}
    for name, d in drift.items():
        path = work / "thermal" / f"{name}.exr"
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(path), (image + d).astype(np.float32))
    text = (work / "survey.toml").read_text().replace('values = "celsius"', 'values = "celsius"\nharmonise = "offset"')
    (work / "survey.toml").write_text(text)
    ref = texel_truth(tiny, 256)
    errors = {}
    for mode in ("none", "offset"):
        survey = load_survey(work / "survey.toml")
        survey = survey if mode == "offset" else type(survey)(**{**survey.__dict__, "harmonise": "none"})
        bpy.ops.wm.read_homefile(use_empty=True)
        result = bake_run.bake_survey(survey_scene.build_scene(survey, progress=None))
        t = result.texture(result.fusion.result("mean").value)
        inner = np.isfinite(t) & ref["interior"]
        errors[mode] = float(np.mean((t - ref["truth"])[inner]))
        if mode == "offset":
            offsets = {r.name: r.offset for r in result.views}
            from thermal_twin.thermal_addon.scene.projectors import projectors

            for proj in projectors(bpy.context.scene):  # each projector carries its offset (the panel shows it)
                assert proj.data.thermal.offset == pytest.approx(offsets[proj.name.removeprefix("Projector ")])
    base = np.median([offsets[n] for n in offsets if n not in drift])
    assert offsets["view_03"] - base == pytest.approx(1.0, abs=0.05)
    assert offsets["view_06"] - base == pytest.approx(-0.5, abs=0.05)
    assert abs(errors["offset"]) < abs(errors["none"]) and abs(errors["offset"]) < 0.03
