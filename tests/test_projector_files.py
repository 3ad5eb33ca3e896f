"""A headless bake's projector images are OpenEXR files in the twin's projectors/ folder, which
thermal_twin.blend reads by relative paths (issue 36: memory flat in the views, where 1,300
generated images of 5.2 MB each stayed in memory and were packed into the .blend).

The folder is one output of the run: swapped in whole, listed in the manifest file by file, a
damaged image found by the run key, a user's own folder of that name never replaced."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import TINY, run

from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.io import outputs


def _stage(out, files, folder=None):
    with outputs.staged_outputs(out) as stage:
        for name, text in files.items():
            (stage / name).write_text(text)
        if folder is not None:
            (stage / "imgs").mkdir()
            for name, text in folder.items():
                (stage / "imgs" / name).write_text(text)


def test_a_folder_output_is_swapped_in_whole_and_checked_file_by_file(tmp_path):
    out = tmp_path / "out"
    _stage(out, {"a.txt": "1"}, {"v1.exr": "one", "v2.exr": "two"})
    assert sorted(p.name for p in (out / "imgs").iterdir()) == ["v1.exr", "v2.exr"]
    manifest = json.loads((out / outputs.OUTPUTS_MANIFEST).read_text())
    assert manifest["files"] == ["a.txt", "imgs"]
    assert manifest["digests"]["imgs"]["files"]["v2.exr"]["size"] == 3
    assert outputs.intact_outputs(out)
    _stage(out, {"a.txt": "2"}, {"v1.exr": "uno"})  # a run of fewer views: the folder is its own, whole
    assert sorted(p.name for p in (out / "imgs").iterdir()) == ["v1.exr"] and outputs.intact_outputs(out)
    assert not any(p.name.startswith(".staging") for p in out.iterdir())
    (out / "imgs" / "v1.exr").write_text("unx")  # the same size: the digest tells
    assert not outputs.intact_outputs(out)
    _stage(out, {"a.txt": "3"}, {"v1.exr": "uno"})
    shutil.rmtree(out / "imgs")
    assert not outputs.intact_outputs(out)
    _stage(out, {"a.txt": "4"})  # a run without the folder: the last run's goes
    assert not (out / "imgs").exists() and outputs.intact_outputs(out)


def test_a_users_folder_of_the_outputs_name_is_never_replaced(tmp_path):
    out = tmp_path / "out"
    (out / "imgs").mkdir(parents=True)
    (out / "imgs" / "mine.txt").write_text("the user's")
    with pytest.raises(InputError, match="which no earlier run wrote") as refused:
        with outputs.run_stage(out, folders=("imgs",)):
            pass
    assert str(out / "imgs") in str(refused.value)
    with pytest.raises(InputError, match="is a folder, where this run writes its output"):
        _stage(out, {"a.txt": "1"}, {"v1.exr": "one"})
    assert [p.name for p in (out / "imgs").iterdir()] == ["mine.txt"] and not (out / "a.txt").exists()


def test_a_run_stage_is_not_a_leftover_to_the_outputs_stage(tmp_path):
    """The scene build's stage lives through the outputs' own staging (which removes killed runs'
    leftovers), and goes when the run ends."""
    out = tmp_path / "out"
    (out / ".staging.killed").mkdir(parents=True)
    with outputs.run_stage(out) as early:
        (early / "projectors").mkdir()
        (early / "projectors" / "v.exr").write_text("x")
        with outputs.staged_outputs(out) as stage:
            assert not (out / ".staging.killed").exists() and (early / "projectors" / "v.exr").is_file()
            (early / "projectors").rename(stage / "projectors")
    assert not early.exists() and (out / "projectors" / "v.exr").read_text() == "x"


def _projector_images(bpy):
    lights = [o for o in bpy.context.scene.objects if o.type == "LIGHT" and o.data.thermal.is_projector]
    return lights, [o.data.node_tree.nodes["Thermal Image"].image for o in lights]


@pytest.mark.blender
def test_the_twins_blend_reads_its_projector_images_from_the_folder_beside_it(blender, tmp_path, capsys):
    from thermal_twin.thermal_addon.scene.projectors import check_projector_images, projector_values

    out = tmp_path / "out"
    code, said, err = run(capsys, "bake", TINY / "survey.toml", "--out", out, "--resolution", "64", "--no-cache")
    assert code == 0, err
    files = sorted(p.name for p in (out / "projectors").iterdir())
    assert files == [f"Thermal view_{k:02d}.exr" for k in range(8)]
    assert "projectors" in json.loads((out / "report.json").read_text())["files"]
    lights, images = _projector_images(blender)
    assert len(images) == 8
    # the session's images: files where the twin now lies, no pixels held after the bake read them
    assert all(im.source == "FILE" and im.packed_file is None and not im.has_data for im in images)
    assert all((out / "projectors" / f"{im.name}.exr").samefile(im.filepath) for im in images)
    moved = tmp_path / "moved here" / "twin (copy)"  # the twin's folder moved whole, to an odd name
    moved.parent.mkdir()
    shutil.move(out, moved)
    blender.ops.wm.open_mainfile(filepath=str(moved / "thermal_twin.blend"))
    lights, images = _projector_images(blender)
    assert len(images) == 8
    assert all(im.packed_file is None and im.filepath.startswith("//projectors/") for im in images)
    views = [(None, light) for light in lights]
    check_projector_images(views)  # every image found, none blank
    for light, image in zip(lights, images):
        stem = image.name.removeprefix("Thermal ")
        truth = cv2.imread(str(TINY / "thermal" / f"{stem}.exr"), cv2.IMREAD_UNCHANGED).astype(np.float64)
        got = projector_values(light)
        assert got.shape == truth.shape and np.array_equal(np.isnan(got), np.isnan(truth)), stem
        assert np.max(np.abs(got[np.isfinite(got)] - truth[np.isfinite(truth)])) <= 1e-6 * np.nanmax(np.abs(truth))
        assert not image.has_data  # read, then let go
    # File > Save As elsewhere (Blender's default: relative paths remapped): still found
    other = tmp_path / "elsewhere" / "copy.blend"
    other.parent.mkdir()
    blender.ops.wm.save_as_mainfile(filepath=str(other))
    blender.ops.wm.open_mainfile(filepath=str(other))
    lights, images = _projector_images(blender)
    check_projector_images([(None, light) for light in lights])
    assert all(im.packed_file is None for im in images)
    # an image file gone (the .blend copied without its folder, say): named, not baked as blank
    gone = moved / "projectors" / "Thermal view_05.exr"
    gone.unlink()
    with pytest.raises(InputError, match="1 projector") as refused:
        check_projector_images([(None, light) for light in lights])
    assert f"its file {gone} is missing" in str(refused.value)


@pytest.mark.blender
def test_a_damaged_projector_image_is_baked_again_and_a_users_folder_is_refused(blender, tiny, tmp_path, capsys):
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace("resolution = 256", "resolution = 64"))
    out = tmp_path / "out"
    assert run(capsys, "bake", survey, "--out", out)[0] == 0
    image = out / "projectors" / "Thermal view_03.exr"
    first = image.read_bytes()
    image.write_bytes(first[:-1] + bytes([first[-1] ^ 1]))  # the same size: only the digest tells
    code, said, _ = run(capsys, "bake", survey, "--out", out)
    assert code == 0 and "up to date" not in said and "outputs in" in said
    assert image.read_bytes() == first
    mine = tmp_path / "mine"
    (mine / "projectors").mkdir(parents=True)
    (mine / "projectors" / "notes.txt").write_text("my own projector notes")
    code, _, err = run(capsys, "bake", survey, "--out", mine)
    assert code == 2 and str(mine / "projectors") in err and "which no earlier run wrote" in err
    assert [p.name for p in (mine / "projectors").iterdir()] == ["notes.txt"]
    assert sorted(p.name for p in mine.iterdir()) == ["projectors"]  # nothing else made


@pytest.mark.blender
@pytest.mark.parametrize("kept_bytes", [0, 10**9])  # each written as made; all kept until the flush
def test_views_whose_names_make_one_file_name_get_a_file_each(blender, tmp_path, kept_bytes):
    """Two views named apart only by characters a file system refuses, or by case: each image its
    own file, each read back from it as its own values, none holding pixels once written."""
    from thermal_twin.thermal_addon.scene.projectors import ImageFiles, image_pixels, thermal_image

    files = ImageFiles(tmp_path / "projectors", kept_bytes)
    rng = np.random.default_rng(3)
    made = []
    for name in ("Thermal a:b", "Thermal a?b", "Thermal A_B", "Thermal a_b"):
        values = rng.uniform(-10, 40, (6, 8)).astype(np.float32)
        made.append((thermal_image(name, values, np.ones_like(values), files=files), values))
    assert all(im.source == ("FILE" if kept_bytes == 0 else "GENERATED") for im, _ in made)
    files.flush()
    assert all(im.source == "FILE" and not im.has_data for im, _ in made)
    assert len({Path(im.filepath).name.lower() for im, _ in made}) == 4
    assert len(list((tmp_path / "projectors").iterdir())) == 4
    for image, values in made:
        got = image_pixels(image).reshape(6, 8, 4)[::-1, :, 3]
        assert np.array_equal(got, values) and not image.has_data


@pytest.mark.blender
def test_projectors_copied_from_a_template_are_the_projectors_built_one_by_one(blender, tmp_path):
    """A scene build copies each camera's template light: the copy's node tree is the tree
    build_light_tree makes (every node, its settings and inputs, every link), it reads its own
    view's image, and no template is left in the file."""
    import bpy

    from thermal_twin.thermal_addon.camera.models import Camera
    from thermal_twin.thermal_addon.scene import projectors as proj
    from thermal_twin.thermal_addon.scene.transaction import atomic

    rng = np.random.default_rng(8)
    cameras = [Camera("OPENCV_FISHEYE", 640, 512, (520.0, 521.0, 320.5, 255.5, -0.02, 0.003, 0.0, 0.0)),
               Camera("PINHOLE", 160, 120, (150.0, 151.0, 80.0, 60.0))]

    def tree(light):
        nodes = light.node_tree.nodes
        out = {}
        for n in nodes:
            inputs = []
            for sock in n.inputs:
                v = getattr(sock, "default_value", None)
                inputs.append((sock.identifier, tuple(v) if hasattr(v, "__len__") else v))
            out[n.name] = (n.bl_idname, getattr(n, "operation", None), getattr(n, "interpolation", None),
                           getattr(n, "node_tree", None) and n.node_tree.name, tuple(inputs))
        links = sorted((ln.from_node.name, ln.from_socket.identifier, ln.to_node.name, ln.to_socket.identifier)
                       for ln in light.node_tree.links)
        return out, links, light.spot_size, light.energy, light.shadow_soft_size

    lights_before = set(bpy.data.lights.keys())
    templates = proj.LightTemplates()
    with atomic() as txn:
        for k in range(6):
            camera = cameras[int(rng.integers(2))]
            lookup = ("linear", "nearest")[int(rng.integers(2))]
            values = rng.uniform(0, 40, (camera.height, camera.width)).astype(np.float32)
            image = proj.thermal_image(f"Thermal t{k}", values, np.ones_like(values), txn)
            copied = txn.track(templates.light(f"Projector t{k}", camera, image, lookup))
            built = txn.track(proj._projector_light(f"Projector b{k}", camera, image, lookup))
            assert tree(copied) == tree(built)
            assert copied.node_tree.nodes[proj.IMAGE_NODE].image == image and copied.name == f"Projector t{k}"
            assert copied.node_tree is not built.node_tree
    templates.remove()
    assert not [n for n in bpy.data.lights.keys() if n not in lights_before and "template" in n]
