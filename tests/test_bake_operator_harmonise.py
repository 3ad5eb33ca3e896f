"""The Bake Thermal Texture operator harmonises the views as `thermal bake` does: the same offsets
and the same fused values from the same projectors, a planted offset found, and a mode that needs
capture times refused (an ERROR naming the projector) where the images have none."""

import dataclasses

import numpy as np
import pytest
from conftest import ROOT, dataset

pytestmark = pytest.mark.blender

PLANTED = 2.0  # added to one view's values (survey units)
# The operator poses each view from its projector's float32 Blender matrix: about 1e-4 px away
# from the reconstruction's float64 pose on the real survey, where the images change by up to a few
# C a pixel (measured: 2.9e-4 C there, 6e-6 C on the tiny survey's smooth images)
TOLERANCE = 1e-3  # survey units (C)


def _scene(bpy, survey):
    from thermal_twin.thermal_addon.app import survey_scene

    bpy.ops.wm.read_homefile(use_empty=True)
    scene_data = survey_scene.build_scene(survey, progress=None)
    s = bpy.context.scene.thermal
    b = survey.bake
    s.resolution, s.engine, s.fusion = b.resolution, b.engine, b.fusion
    s.max_incidence_deg, s.min_views, s.harmonise = b.max_incidence_deg, b.min_views, survey.harmonise
    bpy.context.view_layer.objects.active = scene_data.target
    return scene_data


def _operator_bake(bpy, monkeypatch):
    """The operator's result (its BakeResult, as it hands it to apply_result)."""
    from thermal_twin.thermal_addon.scene import bake_result

    seen = []
    apply_result = bake_result.apply_result
    monkeypatch.setattr(bake_result, "apply_result", lambda scene, target, result, *a: seen.append(result)
                        or apply_result(scene, target, result, *a))
    assert bpy.ops.thermal.bake_texture() == {"FINISHED"}
    return seen[0]


def _offsets(scene_data):
    return np.array([proj.data.thermal.offset for _, proj in scene_data.views])


def test_the_operator_finds_a_planted_offset_as_the_bake_command(blender, monkeypatch):
    from thermal_twin.thermal_addon.app import bake_run
    from thermal_twin.thermal_addon.scene.projectors import IMAGE_NODE
    from thermal_twin.thermal_addon.survey import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml").with_bake(
        resolution=128, engine="projection", fusion="median")
    survey = dataclasses.replace(survey, harmonise="offset")
    scene_data = _scene(blender, survey)
    planted = scene_data.views[3][1]
    image = planted.data.node_tree.nodes[IMAGE_NODE].image
    px = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(-1, 4)
    px[:, 0] += PLANTED * px[:, 1]  # R = value * w: every value of this view PLANTED higher
    image.pixels.foreach_set(px.ravel())
    command = bake_run.bake_survey(scene_data, modes=("median",))
    expected = _offsets(scene_data)
    for _, proj in scene_data.views:
        proj.data.thermal.offset = 0.0
    result = _operator_bake(blender, monkeypatch)
    offsets = _offsets(scene_data)
    # the operator poses each view from its projector's Blender matrix (float32, as a user may have
    # moved it), the command from the reconstruction (float64): the same up to that rounding
    assert np.abs(offsets - expected).max() < TOLERANCE
    assert np.array_equal(offsets, np.float32([r.offset for r in result.views]))  # the panel's float32 property
    others = np.delete(offsets, 3)
    assert offsets[3] - np.median(others) == pytest.approx(PLANTED, abs=0.01) and np.abs(others).max() < 0.01
    _same_twin(result, command)


def _same_twin(result, command):
    a, b = result.fusion.result("median").value, command.fusion.result("median").value
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmax(np.abs(a - b)) < TOLERANCE


def test_a_timed_mode_without_capture_times_estimates_the_views_as_the_bake_command(blender, monkeypatch):
    """harmonise = "smooth" on EXRs (no EXIF capture time on any projector): the operator estimates
    every view it bakes, as the command does, and finds the planted offset (times would only fill
    in a view that shares too little with the others)."""
    from thermal_twin.thermal_addon.app import bake_run
    from thermal_twin.thermal_addon.scene.projectors import IMAGE_NODE
    from thermal_twin.thermal_addon.survey import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml").with_bake(
        resolution=128, engine="projection", fusion="median")
    scene_data = _scene(blender, dataclasses.replace(survey, harmonise="smooth"))
    assert not any(proj.data.thermal.captured_at for _, proj in scene_data.views)  # EXR images: no EXIF
    image = scene_data.views[3][1].data.node_tree.nodes[IMAGE_NODE].image
    px = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(-1, 4)
    px[:, 0] += PLANTED * px[:, 1]
    image.pixels.foreach_set(px.ravel())
    command = bake_run.bake_survey(scene_data, modes=("median",))
    expected = _offsets(scene_data)
    result = _operator_bake(blender, monkeypatch)
    offsets = _offsets(scene_data)
    assert np.abs(offsets - expected).max() < TOLERANCE
    others = np.delete(offsets, 3)
    assert offsets[3] - np.median(others) == pytest.approx(PLANTED, abs=0.01) and np.abs(others).max() < 0.01
    _same_twin(result, command)


def test_the_operator_harmonises_real_views_in_capture_time_as_the_bake_command(blender, monkeypatch, tmp_path):
    """Ten DJI R-JPEGs: each projector keeps its EXIF capture time, and harmonise = "smooth" gives
    the operator the command's offsets and twin."""
    from thermal_twin.thermal_addon.app import bake_run
    from thermal_twin.thermal_addon.reconstruct import terrain_from_model
    from thermal_twin.thermal_addon.survey import load_survey

    sparse = dataset("dji_m2ea_nadir", "colmap_sparse")
    images = tmp_path / "images"
    images.mkdir()
    for f in sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[8:18]:
        (images / f.name).symlink_to(f)
    terrain_from_model(sparse, tmp_path / "terrain.obj")
    (tmp_path / "survey.toml").write_text(f"""name = "gui"
[reconstruction]
colmap = "{sparse}"
mesh = "terrain.obj"
[thermal]
images = "images"
pairing = "colmap"
format = "dji_rjpeg"
values = "celsius"
harmonise = "smooth"
[bake]
resolution = 256
fusion = "median"
engine = "projection"
max_incidence_deg = 70
""")
    survey = load_survey(tmp_path / "survey.toml")
    scene_data = _scene(blender, survey)
    stamps = [proj.data.thermal.captured_at for _, proj in scene_data.views]
    assert len(stamps) == 10 and all(len(s) == 19 for s in stamps) and len(set(stamps)) > 5
    command = bake_run.bake_survey(scene_data, modes=("median",))
    expected = _offsets(scene_data)
    assert np.abs(expected).max() > 0.3  # the real views' drift
    for _, proj in scene_data.views:
        proj.data.thermal.offset = 0.0
    result = _operator_bake(blender, monkeypatch)
    assert np.abs(_offsets(scene_data) - expected).max() < TOLERANCE
    _same_twin(result, command)
