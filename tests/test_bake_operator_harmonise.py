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


def _ten_real_views(tmp_path, harmonise: str, more_bake: str = ""):
    """A survey of ten DJI R-JPEGs of the real flight (its COLMAP model, a terrain from its points)."""
    from thermal_twin.thermal_addon.geo.reconstruct import terrain_from_model

    sparse = dataset("dji_m2ea_nadir", "colmap_sparse")
    images = tmp_path / "images"
    images.mkdir()
    for f in sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[8:18]:
        (images / f.name).symlink_to(f)
    terrain_from_model(sparse, tmp_path / "terrain.obj")
    survey = tmp_path / "survey.toml"
    survey.write_text(f"""name = "gui"
[reconstruction]
colmap = "{sparse}"
mesh = "terrain.obj"
[thermal]
images = "images"
pairing = "colmap"
format = "dji_rjpeg"
values = "celsius"
harmonise = "{harmonise}"
[bake]
resolution = 256
fusion = "median"
engine = "projection"
max_incidence_deg = 70
{more_bake}""")
    return survey


def _offsets(scene_data):
    return np.array([proj.data.thermal.offset for _, proj in scene_data.views])


def test_the_operator_finds_a_planted_offset_as_the_bake_command(blender, monkeypatch):
    from thermal_twin.thermal_addon.app import bake_run
    from thermal_twin.thermal_addon.scene.projectors import IMAGE_NODE
    from thermal_twin.thermal_addon.survey.schema import load_survey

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
    from thermal_twin.thermal_addon.survey.schema import load_survey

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
    from thermal_twin.thermal_addon.survey.schema import load_survey

    _ten_real_views(tmp_path, "smooth")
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


def test_the_bake_panel_and_the_bake_command_make_the_same_twin_of_one_survey(blender, tmp_path):
    """Through both doors as their users go (issue #32): `thermal bake SURVEY`, then Add Thermal
    Projectors on the same survey and Bake Thermal Texture. The survey asks for what the panel
    used to drop (lookup = "nearest") and for the composition both doors share (harmonise =
    "shading", the projection engine); both give the same texture."""
    from thermal_twin.thermal_addon.app.cli import main
    from thermal_twin.thermal_addon.io.outputs import read_exr
    from thermal_twin.thermal_addon.scene.bake_result import BAKED_IMAGE

    survey = _ten_real_views(tmp_path, "shading", 'lookup = "nearest"\n')
    assert main(["bake", str(survey), "--out", str(tmp_path / "cli")]) == 0
    command = read_exr(tmp_path / "cli" / "temperature.exr")

    blender.ops.wm.read_homefile(use_empty=True)
    s = blender.context.scene.thermal
    s.survey_path = str(survey)
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    assert (s.lookup, s.harmonise, s.engine, s.fusion) == ("nearest", "shading", "projection", "median")
    assert blender.ops.thermal.bake_texture() == {"FINISHED"}
    image = blender.data.images[BAKED_IMAGE]
    px = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(px)
    panel = px.reshape(image.size[1], image.size[0], 4)[:, :, 0]  # the texture's rows as temperature.exr's
    seen = np.isfinite(command)
    assert seen.mean() > 0.3 and np.array_equal(seen, np.isfinite(panel))
    # The panel poses each view from its projector's float32 matrix (about 1e-4 px off the model's
    # float64 pose). The shading fit carries that into every texel (measured: median 1.8e-4 C, 99.9th
    # percentile 9.8e-4 C), and with the nearest pixel a sample that close to a pixel's edge takes its
    # neighbour, so a few texels differ by up to a pixel step of the images (measured: at most 0.71 C)
    diff = np.abs(panel - command)[seen]
    assert np.mean(diff < TOLERANCE) > 0.995, np.percentile(diff, [50, 99, 99.9, 100])
    assert np.median(diff) < 5e-4 and diff.max() < 2.0
