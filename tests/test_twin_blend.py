"""The thermal_twin.blend a batch bake saves opens ready to look at: the cameras with their
projectors, the points, a scene camera framing the twin, the review on the mesh, a legend that
renders, Cycles."""

import cv2
import numpy as np
import pytest
from conftest import ROOT

from thermal_twin.thermal_addon.app.cli import main
from thermal_twin.thermal_addon.io import colormaps

pytestmark = pytest.mark.blender


def test_the_saved_twin_is_ready_to_review(blender, tmp_path):
    survey = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"
    out = tmp_path / "out"
    assert main(["bake", str(survey), "--out", str(out), "--resolution", "64", "--no-cache"]) == 0
    blender.ops.wm.open_mainfile(filepath=str(out / "thermal_twin.blend"))
    scene = blender.context.scene
    objects = scene.objects
    cameras = [o for o in objects if o.type == "CAMERA" and o.name != "Thermal Twin View"]
    projectors = [o for o in objects if o.type == "LIGHT" and o.data.thermal.is_projector]
    assert len(cameras) == 8 and len(projectors) == 8
    assert all(p.parent in cameras for p in projectors)
    for p in projectors:  # each projector sits at its camera (pairing = "colmap": no rig)
        assert np.allclose(np.array(p.matrix_world), np.array(p.parent.matrix_world), atol=1e-5)
    points = [o for c in blender.data.collections if c.get("thermal_kind") == "Points" for o in c.all_objects]
    assert points and all(o.hide_render and not o.hide_viewport for o in points)
    assert scene.camera is not None and scene.camera.name == "Thermal Twin View"
    assert scene.render.engine == "CYCLES" and scene.view_settings.view_transform == "Standard"
    mesh = next(o for o in objects if o.type == "MESH" and "Thermal Review" in o.modifiers)
    assert mesh.modifiers["Thermal Review"].show_render
    legend = objects["Thermal Legend"]
    assert legend.parent == scene.camera and not legend.hide_render
    # a render from the scene camera shows the legend's bar: the map's top colour at its top end
    scene.render.resolution_x, scene.render.resolution_y = 320, 200
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(tmp_path / "render.png")
    blender.ops.render.render(write_still=True)
    rendered = cv2.imread(str(tmp_path / "render.png"))[..., ::-1].astype(float)
    top, bottom = colormaps.table()[-1] * 255, colormaps.table()[0] * 255
    right = rendered[:, 240:]
    assert np.abs(right - top).sum(axis=2).min() < 12 and np.abs(right - bottom).sum(axis=2).min() < 12


def test_the_saved_twin_keeps_its_textures_without_the_exrs_beside_it(blender, tmp_path):
    """The .blend's result images are temperature.exr and views.exr packed as they were written:
    the same float32 values (NaN kept) after the .blend left the folder without them."""
    import shutil

    from thermal_twin.thermal_addon.io.outputs import read_exr
    from thermal_twin.thermal_addon.scene.bake_result import BAKED_IMAGE, VIEWS_IMAGE

    survey = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"
    out = tmp_path / "out"
    assert main(["bake", str(survey), "--out", str(out), "--resolution", "64", "--no-cache"]) == 0
    truths = {BAKED_IMAGE: read_exr(out / "temperature.exr"), VIEWS_IMAGE: read_exr(out / "views.exr")}
    alone = tmp_path / "only the blend" / "twin.blend"
    alone.parent.mkdir()
    shutil.copy(out / "thermal_twin.blend", alone)
    blender.ops.wm.open_mainfile(filepath=str(alone))
    for name, truth in truths.items():
        image = blender.data.images[name]
        assert image.packed_file is not None and image.is_float, name
        assert image.colorspace_settings.name == "Non-Color", name
        w, h = image.size
        pixels = np.empty(w * h * 4, np.float32)
        image.pixels.foreach_get(pixels)
        pixels = pixels.reshape(h, w, 4)
        assert np.isfinite(truth).any() and (np.isnan(truth).any() or name == VIEWS_IMAGE)  # counts: 0 unseen
        for channel in range(3):  # the file's one channel in R, G and B, as float_image writes them
            assert np.array_equal(pixels[..., channel], truth, equal_nan=True), (name, channel)
        assert np.all(pixels[..., 3] == 1.0)
    assert blender.data.images[BAKED_IMAGE]["thermal_units"] in ("C", "raw")


def test_a_session_writing_over_the_saved_twins_texture_keeps_it_through_save(blender, tmp_path):
    """The twin's Thermal Temperature reads a packed file; a Blender session that writes new values
    into it (a bake in the GUI) has them packed by the save and gets them back bit for bit."""
    from thermal_twin.thermal_addon.scene import review
    from thermal_twin.thermal_addon.scene.bake_result import BAKED_IMAGE
    from thermal_twin.thermal_addon.scene.kept_images import pack_changed

    survey = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"
    out = tmp_path / "out"
    assert main(["bake", str(survey), "--out", str(out), "--resolution", "64", "--no-cache"]) == 0
    blender.ops.wm.open_mainfile(filepath=str(out / "thermal_twin.blend"))
    before = blender.data.images[BAKED_IMAGE]
    assert before.source == "FILE" and before.packed_file is not None
    values = np.random.default_rng(5).normal(20.0, 3.0, (64, 64)).astype(np.float32)
    values[:5] = np.nan
    assert review.float_image(BAKED_IMAGE, values) == before  # the same image, written over
    assert BAKED_IMAGE in pack_changed()
    blender.ops.wm.save_as_mainfile(filepath=str(tmp_path / "rebaked.blend"))
    blender.ops.wm.open_mainfile(filepath=str(tmp_path / "rebaked.blend"))
    image = blender.data.images[BAKED_IMAGE]
    pixels = np.empty(64 * 64 * 4, np.float32)
    image.pixels.foreach_get(pixels)
    assert np.array_equal(pixels.reshape(64, 64, 4)[..., 0], values, equal_nan=True)
