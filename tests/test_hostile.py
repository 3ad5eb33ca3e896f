"""Hostile inputs and faults (issue 13): every case ends with a clear message naming the file or
the setting (exit 2 for bad input, exit 1 with one line for a failure while running), never a
traceback or a hang, never a half-written or mixed output folder, never a changed scene.

Each test works on a private copy of the tiny pinhole survey (8 views, degrees C).
"""

import errno
import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import MODEL, ROOT, TINY, run


def set_bake(survey, **values):
    """Replace or add keys of the survey's [bake] table."""
    text = survey.read_text()
    head, _, bake = text.partition("[bake]\n")
    lines = [ln for ln in bake.splitlines() if ln.split("=")[0].strip() not in values]
    lines += [f"{k} = {v}" for k, v in values.items()]
    survey.write_text(head + "[bake]\n" + "\n".join(lines) + "\n")


def files_of(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


# --- COLMAP models: hangs and silent garbage -------------------------------------------------------


def test_random_bytes_as_frames_bin_is_named(tiny, capsys):
    path = tiny / MODEL / "frames.bin"
    path.write_bytes(np.random.default_rng(1).integers(0, 256, path.stat().st_size, np.uint8).tobytes())
    for command in ("info", "check"):
        target = tiny / MODEL if command == "info" else tiny / "survey.toml"
        code, _, err = run(capsys, command, target)
        assert code == 2 and "frames.bin" in err


def test_a_frame_with_a_huge_data_count_is_named(tiny, capsys):
    path = tiny / MODEL / "frames.bin"
    data = bytearray(path.read_bytes())
    data[8 + 4 + 4 + 56:8 + 4 + 4 + 56 + 4] = struct.pack("<I", 2**32 - 1)  # first frame's num_data_ids
    path.write_bytes(bytes(data))
    code, _, err = run(capsys, "info", tiny / MODEL)
    assert code == 2 and "frames.bin" in err and "runs past the end" in err


def test_rigs_bin_missing_its_last_byte_is_named(tiny, capsys):
    path = tiny / MODEL / "rigs.bin"
    path.write_bytes(path.read_bytes()[:-1])
    code, _, err = run(capsys, "check", tiny / "survey.toml")
    assert code == 2 and "rigs.bin" in err


def _rewrite_camera(model_dir, params):
    import pycolmap

    rec = pycolmap.Reconstruction(str(model_dir))
    camera = rec.cameras[next(iter(rec.cameras))]
    camera.params = params
    rec.write_binary(str(model_dir))


@pytest.mark.parametrize("focal", [0.0, -140.0])
def test_a_camera_without_a_positive_focal_length_is_named(tiny, capsys, focal):
    _rewrite_camera(tiny / MODEL, [focal, focal, 81.3, 63.2])
    code, _, err = run(capsys, "check", tiny / "survey.toml")
    assert code == 2 and "camera 1" in err and "focal length" in err and str(tiny / MODEL) in err


@pytest.mark.parametrize("pose", ["nan quaternion", "zero quaternion", "infinite translation"])
def test_an_image_without_a_valid_pose_is_named(tiny, capsys, pose):
    path = tiny / MODEL / "frames.bin"
    data = bytearray(path.read_bytes())
    q_at, t_at = 8 + 8, 8 + 8 + 32  # the first frame: id, rig id, then rig_from_world
    if pose == "nan quaternion":
        data[q_at:q_at + 8] = struct.pack("<d", float("nan"))
    elif pose == "zero quaternion":
        data[q_at:q_at + 32] = struct.pack("<4d", 0, 0, 0, 0)
    else:
        data[t_at:t_at + 8] = struct.pack("<d", float("inf"))
    path.write_bytes(bytes(data))
    code, _, err = run(capsys, "check", tiny / "survey.toml")
    assert code == 2 and "has no valid pose" in err and "view_" in err and str(tiny / MODEL) in err


# --- settings ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("key, value", [("edge_margin_px", "inf"), ("max_incidence_deg", "nan"),
                                        ("component_edge_px", "-inf"), ("edge_margin_px", "5000")])
def test_bake_settings_must_be_finite_and_in_range(tiny, capsys, key, value):
    set_bake(tiny / "survey.toml", **{key: value})
    code, _, err = run(capsys, "check", tiny / "survey.toml")
    assert code == 2 and key in err and "survey.toml" in err


def test_a_radiometric_line_must_be_finite(tiny, capsys):
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace('values = "celsius"', 'values = "raw"')
                      + "\n[radiometry]\nslope = nan\nintercept = 0.0\n")
    code, _, err = run(capsys, "check", survey)
    assert code == 2 and "slope" in err and "finite" in err


@pytest.mark.blender
def test_min_views_beyond_the_survey_is_refused(tiny, tmp_path, capsys):
    set_bake(tiny / "survey.toml", min_views=1000)
    code, _, err = run(capsys, "bake", tiny / "survey.toml", "--out", tmp_path / "out")
    assert code == 2 and "min_views" in err and "8 views" in err
    assert files_of(tmp_path / "out") == []


@pytest.mark.blender
def test_a_twin_that_nothing_sees_is_an_error_and_a_blind_view_a_warning(tiny, tmp_path, capsys):
    """Every pose looks away from the mesh: each view is named, the bake exits 2, writes nothing."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(tiny / MODEL))
    for frame in rec.frames.values():
        pose = frame.rig_from_world
        pose.translation = pose.translation + np.array([0.0, 0.0, -1000.0])  # the mesh 1 km behind
        frame.rig_from_world = pose
    rec.write_binary(str(tiny / MODEL))
    set_bake(tiny / "survey.toml", resolution=64)
    code, _, err = run(capsys, "bake", tiny / "survey.toml", "--out", tmp_path / "out", "--no-cache")
    assert code == 2 and "no texel of the mesh was seen" in err
    assert err.count("sees none of the mesh") == 8 and "view_03" in err
    assert files_of(tmp_path / "out") == []


# --- pairing = "colmap": COLMAP images without their thermal image ------------------------------------


@pytest.mark.parametrize("how", ["deleted", "dangling link", "folder"])
def test_a_missing_thermal_image_is_named_in_check_and_report(tiny, tmp_path, capsys, how):
    image = tiny / "thermal" / "view_05.exr"
    image.unlink()
    if how == "dangling link":
        image.symlink_to(tiny / "nowhere.exr")
    elif how == "folder":
        image.mkdir()
    code, out, err = run(capsys, "check", tiny / "survey.toml")
    assert code == 0 and "warning:" in err and "view_05" in err and "1 warnings" in out
    if how == "dangling link":
        assert "broken link" in err
    if how == "folder":
        assert "is a folder" in err
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace("[thermal]\n", '[thermal]\nmissing_images = "error"\n'))
    code, _, err = run(capsys, "check", survey)
    assert code == 2 and "view_05" in err and "missing_images" in err


@pytest.mark.blender
def test_a_missing_thermal_image_is_in_the_reports_rejected_list(tiny, tmp_path, capsys):
    (tiny / "thermal" / "view_05.exr").unlink()
    set_bake(tiny / "survey.toml", resolution=64)
    code, _, err = run(capsys, "bake", tiny / "survey.toml", "--out", tmp_path / "out")
    assert code == 0 and "view_05" in err and "warning:" in err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    rejected = {r["image"]: r["reason"] for r in report["views"]["rejected"]}
    assert "view_05.png" in rejected and "thermal image" in rejected["view_05.png"]
    assert any("view_05" in w for w in report["warnings"])
    assert len(report["views"]["used"]) == 7


# --- the view cache --------------------------------------------------------------------------------------


def _bake(capsys, survey, out, *more):
    code, _, err = run(capsys, "bake", survey, "--out", out, *more)
    return code, err


@pytest.fixture
def baked(tiny, tmp_path, capsys):
    """The tiny survey baked once at 64^2 with its cache; returns (survey, out, temperature bytes)."""
    set_bake(tiny / "survey.toml", resolution=64)
    out = tmp_path / "out"
    code, err = _bake(capsys, tiny / "survey.toml", out)
    assert code == 0, err
    return tiny / "survey.toml", out, (out / "temperature.exr").read_bytes()


def _entries(out):
    return sorted((out / "cache").glob("*.npz"))


@pytest.mark.blender
@pytest.mark.parametrize("damage", ["altered values", "truncated", "zero bytes", "bit flip"])
def test_a_damaged_cache_entry_is_named_dropped_and_baked_again(baked, capsys, damage):
    survey, out, first = baked
    entry = _entries(out)[3]
    if damage == "altered values":  # well-formed, only the numbers changed (a 992 C error once came through)
        with np.load(entry) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["value"] = arrays["value"] + 992.0
        np.savez(entry.with_suffix(""), **arrays)
    elif damage == "truncated":
        entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    elif damage == "zero bytes":
        entry.write_bytes(b"")
    else:
        data = bytearray(entry.read_bytes())
        data[len(data) // 2] ^= 0x10
        entry.write_bytes(bytes(data))
    code, err = _bake(capsys, survey, out, "--force")  # unchanged inputs: without --force the folder is up to date
    assert code == 0 and entry.name in err and "damaged cache entry" in err
    report = json.loads((out / "report.json").read_text())
    assert [d["file"] for d in report["cache"]["damaged"]] == [str(entry)]
    assert report["cache"]["views_baked"] == 1 and report["cache"]["views_from_cache"] == 7
    assert (out / "temperature.exr").read_bytes() == first  # the same machine: the same floats


@pytest.mark.blender
def test_a_garbage_cache_manifest_drops_the_cache_and_bakes_again(baked, capsys):
    survey, out, first = baked
    (out / "cache" / "manifest.json").write_text("{ not json")
    code, err = _bake(capsys, survey, out, "--force")
    assert code == 0 and "manifest.json" in err
    report = json.loads((out / "report.json").read_text())
    assert report["cache"]["views_baked"] == 8 and len(report["cache"]["damaged"]) == 8
    assert (out / "temperature.exr").read_bytes() == first


@pytest.mark.blender
def test_a_cache_path_that_is_a_file_is_named(tiny, tmp_path, capsys):
    set_bake(tiny / "survey.toml", resolution=64)
    out = tmp_path / "out"
    out.mkdir()
    (out / "cache").write_text("not a folder")
    code, err = _bake(capsys, tiny / "survey.toml", out)
    assert code == 2 and str(out / "cache") in err and "is a file" in err
    assert files_of(out) == ["cache"]


# --- files and folders that are not what they should be ----------------------------------------------


def test_a_survey_that_is_not_utf8_is_named(tiny, capsys):
    survey = tiny / "survey.toml"
    survey.write_bytes(survey.read_bytes().replace(b"Tiny", b"T\xefny"))
    code, _, err = run(capsys, "check", survey)
    assert code == 2 and "survey.toml" in err and "UTF-8" in err


@pytest.mark.parametrize("what", ["images", "mesh", "colmap", "survey"])
def test_a_symlink_loop_is_named(tiny, tmp_path, capsys, what):
    loop = tmp_path / "loop"
    loop.symlink_to(tmp_path / "loop")
    survey = tiny / "survey.toml"
    text = survey.read_text()
    key = {"images": 'images = "thermal"', "mesh": 'mesh = "mesh.obj"', "colmap": f'colmap = "{MODEL}"'}
    if what == "survey":
        survey = loop
    else:
        survey.write_text(text.replace(key[what], f'{key[what].split(" =")[0]} = "{loop}"'))
    code, _, err = run(capsys, "check", survey)
    assert code == 2 and str(loop) in err and "loop" in err


@pytest.mark.blender
def test_an_output_path_that_is_a_file_is_named(tiny, tmp_path, capsys):
    out = tmp_path / "out"
    out.write_text("a file")
    code, err = _bake(capsys, tiny / "survey.toml", out)
    assert code == 2 and str(out) in err and "is a file" in err


@pytest.mark.blender
def test_a_read_only_output_folder_is_named(tiny, tmp_path, capsys, monkeypatch):
    """Root writes into chmod 555 folders, so the read-only file system (EROFS) is simulated
    where the output folder is first written to."""
    import tempfile

    real = tempfile.TemporaryFile
    out = tmp_path / "out"
    out.mkdir()

    def read_only(*args, dir=None, **kwargs):
        if dir is not None and os.path.samefile(dir, out):
            raise OSError(errno.EROFS, "Read-only file system")
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "TemporaryFile", read_only)
    code, err = _bake(capsys, tiny / "survey.toml", out)
    assert code == 2 and str(out) in err and "Read-only" in err


@pytest.mark.blender
def test_a_full_disk_fails_in_one_line_and_leaves_no_temporary_file(tiny, tmp_path, capsys, monkeypatch):
    from thermal_twin.thermal_addon.io import view_cache

    set_bake(tiny / "survey.toml", resolution=64)
    out = tmp_path / "out"
    calls = []

    def full(fd):
        calls.append(fd)
        if len(calls) > 3:  # the manifest and two entries fit, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(view_cache.os, "fsync", full)
    code, err = _bake(capsys, tiny / "survey.toml", out)
    assert code == 1 and "No space left on device" in err and len(err.strip().splitlines()[-1]) < 300
    assert not [p for p in (out / "cache").iterdir() if ".tmp" in p.name]
    assert not (out / "report.json").exists()


@pytest.mark.blender
def test_a_shard_beyond_the_survey_is_refused(tiny, tmp_path, capsys):
    code, err = _bake(capsys, tiny / "survey.toml", tmp_path / "out", "--views", "100:200")
    assert code == 2 and "--views 100:200" in err and "8 views" in err
    assert files_of(tmp_path / "out") == []


@pytest.mark.blender
def test_objects_as_components_on_a_mesh_without_materials(tiny, tmp_path, capsys):
    """OBJ objects without materials: one component per object, no error."""
    obj = tiny / "mesh.obj"
    obj.write_text("\n".join(ln for ln in obj.read_text().splitlines() if not ln.startswith(("usemtl", "mtllib"))))
    (tiny / "mesh.mtl").unlink()
    survey = tiny / "survey.toml"
    set_bake(survey, resolution=64)
    survey.write_text(survey.read_text() + '\n[components]\nsource = "objects"\n')
    code, err = _bake(capsys, survey, tmp_path / "out")
    assert code == 0, err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert len(report["components"]) >= 1


# --- outputs: one run's files, always ----------------------------------------------------------------


@pytest.mark.blender
def test_an_interrupted_swap_leaves_a_marker_that_readers_refuse(baked, capsys, monkeypatch):
    """A run killed while its files are swapped in: the folder says INCOMPLETE, report and export
    refuse it, and the next run completes and leaves one run's files."""
    from thermal_twin.thermal_addon.io import outputs

    survey, out, _ = baked
    before = files_of(out)
    real, moved = os.replace, []

    def dies_midway(src, dst):
        if Path(src).parent.name.startswith(".staging."):  # the swap, not a file written inside the stage
            moved.append(dst)
            if len(moved) == 4:
                raise KeyboardInterrupt  # what a kill looks like from inside, as near as Python gets
        return real(src, dst)

    monkeypatch.setattr(outputs.os, "replace", dies_midway)
    with pytest.raises(KeyboardInterrupt):
        run(capsys, "bake", survey, "--out", out, "--fusion", "median")
    monkeypatch.undo()
    assert (out / "INCOMPLETE").is_file()
    for argv in (("report", out), ("export", out, "--format", "csv", "--out", out / "x.csv")):
        code, _, err = run(capsys, *argv)
        assert code == 2 and "interrupted" in err and str(out) in err
    code, err = _bake(capsys, survey, out, "--fusion", "median")
    assert code == 0, err
    assert not (out / "INCOMPLETE").exists() and files_of(out) == before
    assert json.loads((out / "report.json").read_text())["fusion"] == "median"


@pytest.mark.blender
def test_a_killed_rebake_never_mixes_two_runs(baked, tmp_path):
    """A real SIGKILL at moments through a second bake (other fusion): the folder holds the first
    run's files, whole, or (killed inside the swap) says INCOMPLETE."""
    import signal
    import time

    survey, out, first = baked
    report_before = (out / "report.json").read_bytes()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for delay in (2.0, 6.0, 10.0):
        proc = subprocess.Popen([sys.executable, "-m", "thermal_addon", "bake", str(survey), "--out", str(out),
                                 "--fusion", "max", "--no-cache"], cwd=ROOT, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if (out / "INCOMPLETE").exists():
            continue  # killed inside the swap: readers refuse (test above)
        # a killed run's lock file stays (the system released its lock): not an output either
        names = [n for n in files_of(out) if not n.startswith((".staging.", "cache/", ".thermal_lock"))]
        report = json.loads((out / "report.json").read_text())
        if report["fusion"] == "mean":
            assert (out / "report.json").read_bytes() == report_before
            assert (out / "temperature.exr").read_bytes() == first
        # the manifest lists a folder output (projectors/) as one entry
        assert set(json.loads((out / ".thermal_outputs.json").read_text())["files"]) == {
            n.split("/")[0] for n in names} - {".thermal_outputs.json"}


@pytest.mark.blender
def test_fuse_of_shards_with_different_fusion_says_which_it_used(tiny, tmp_path, capsys):
    survey = tiny / "survey.toml"
    set_bake(survey, resolution=64, fusion='"median"')
    for spec, mode, folder in (("0:4", "mean", "a"), ("4:8", "max", "b")):
        code, err = _bake(capsys, survey, tmp_path / folder, "--views", spec, "--cache-only", "--fusion", mode)
        assert code == 0, err
    code, _, err = run(capsys, "fuse", tmp_path / "a", tmp_path / "b", "--out", tmp_path / "fused")
    assert code == 0 and "max, mean" in err
    report = json.loads((tmp_path / "fused" / "report.json").read_text())
    assert report["fusion"] == "median" and "survey" in report["fusion_from"]
    code, _, err = run(capsys, "fuse", tmp_path / "a", tmp_path / "b", "--out", tmp_path / "fused2",
                       "--fusion", "min")
    assert code == 0
    assert json.loads((tmp_path / "fused2" / "report.json").read_text())["fusion"] == "min"


# --- the user's scene ---------------------------------------------------------------------------------


def _scene_state(bpy):
    scene = bpy.context.scene
    cycles = scene.cycles
    return {
        "engine": scene.render.engine, "samples": cycles.samples, "denoise": cycles.use_denoising,
        "margin": scene.render.bake.margin, "world": scene.world.name if scene.world else None,
        "hide_render": {o.name: o.hide_render for o in scene.objects},
        "slots": {o.name: [s.material.name if s.material else None for s in o.material_slots]
                  for o in scene.objects if o.type == "MESH"},
        "ids": {kind: sorted(i.name for i in getattr(bpy.data, kind))
                for kind in ("objects", "meshes", "materials", "images", "lights", "cameras", "node_groups")},
    }


def _user_scene_without_materials(bpy):
    from thermal_twin.thermal_addon.app import survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    bpy.ops.wm.read_homefile(use_empty=True)
    survey = load_survey(TINY / "survey.toml").with_bake(resolution=64)
    data = survey_scene.build_scene(survey, progress=None)
    target = data.target
    target.data.materials.clear()  # a mesh with no material slots at all
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("User World")
    scene.render.engine = "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in {
        e.identifier for e in scene.render.bl_rna.properties["engine"].enum_items} else "BLENDER_WORKBENCH"
    scene.cycles.samples = 77
    scene.cycles.use_denoising = True
    scene.render.bake.margin = 9
    camera = bpy.data.objects.new("User Camera", bpy.data.cameras.new("User Camera"))
    scene.collection.objects.link(camera)
    lamp = bpy.data.objects.new("User Lamp", bpy.data.lights.new("User Lamp", "SUN"))
    scene.collection.objects.link(lamp)
    bpy.context.view_layer.objects.active = target
    scene.thermal.resolution = 64
    return target


@pytest.mark.blender
def test_baking_a_mesh_without_material_slots_restores_the_scene(blender):
    target = _user_scene_without_materials(blender)
    assert len(target.material_slots) == 0
    # what the bake itself restores; Make Review Ready after it (on by default) changes the camera and
    # render settings on purpose (tests/test_blender_session.py)
    blender.context.scene.thermal.review_after_bake = False
    before = _scene_state(blender)
    assert blender.ops.thermal.bake_texture() == {"FINISHED"}
    after = _scene_state(blender)
    added = {k: sorted(set(after["ids"][k]) - set(before["ids"][k])) for k in after["ids"]}
    assert added["images"] == ["Thermal Temperature", "Thermal Views"]
    assert added["materials"] == ["Thermal Review"] and added["node_groups"] == ["Thermal Review Material"]
    assert not added["objects"] and not added["meshes"] and not added["lights"]
    for key in ("engine", "samples", "denoise", "margin", "world", "hide_render", "slots"):
        assert after[key] == before[key], key


@pytest.mark.blender
def test_restore_runs_every_step_even_when_one_fails(blender, monkeypatch):
    """A failure inside the restore (as the material step once had) still restores the rest."""
    from thermal_twin.thermal_addon.scene import bake

    target = _user_scene_without_materials(blender)
    before = _scene_state(blender)
    monkeypatch.setattr(bake, "_restore_materials", lambda *a: (_ for _ in ()).throw(ValueError("restore broke")))
    with pytest.raises(RuntimeError, match="restore broke"):
        with bake.preserved_scene(blender.context.scene, [target]):
            bake.configure_cycles(blender.context.scene, "CPU")
            bake._isolate(blender.context.scene, target)
    after = _scene_state(blender)
    for key in ("engine", "samples", "denoise", "margin", "world", "hide_render"):
        assert after[key] == before[key], key


@pytest.mark.blender
def test_ensure_uv_returns_the_new_maps_name_every_time(blender):
    """The edit-mode round trip rebuilds the mesh's layers: a reference kept across it once read
    '.uv_select_face' or freed memory. 40 fresh meshes, 40 right names."""
    import bmesh

    from thermal_twin.thermal_addon.scene.bake import ensure_uv

    for k in range(40):
        mesh = blender.data.meshes.new(f"m{k}")
        bm = bmesh.new()
        bmesh.ops.create_cube(bm, size=1.0)
        bm.to_mesh(mesh)
        bm.free()
        obj = blender.data.objects.new(f"o{k}", mesh)
        blender.context.scene.collection.objects.link(obj)
        assert ensure_uv(obj) == "ThermalUV"
        assert obj.data.uv_layers.active.name == "ThermalUV" and len(obj.data.uv_layers) == 1


class _FakeDevice:
    def __init__(self, id_, type_, use):
        self.id, self.type, self.use = id_, type_, use


class _FakeCyclesPreferences:
    """Cycles' add-on preferences on a machine with one CUDA GPU (this one has none): the backend
    enum takes CUDA only, get_devices() lists the CPU and the GPU."""

    def __init__(self):
        self._type = "NONE"
        self.devices = [_FakeDevice("CPU", "CPU", True), _FakeDevice("CUDA_0", "CUDA", False)]

    @property
    def compute_device_type(self):
        return self._type

    @compute_device_type.setter
    def compute_device_type(self, value):
        if value not in ("NONE", "CUDA"):
            raise TypeError(f"enum {value!r} not found")
        self._type = value

    def get_devices(self):
        return self.devices


@pytest.mark.blender
def test_gpu_device_selection_leaves_the_cycles_preferences_as_they_were(blender, monkeypatch):
    """A GPU bake switches Cycles to the GPU backend and its devices; afterwards the user's
    preferences are back (the CPU device in use, the GPU not, no backend)."""
    from thermal_twin.thermal_addon.scene import bake

    prefs = _FakeCyclesPreferences()
    monkeypatch.setattr(bake, "_cycles_preferences", lambda: prefs)
    target = _user_scene_without_materials(blender)
    seen = {}
    with bake.preserved_scene(blender.context.scene, [target]):
        assert bake.select_device("GPU") == "GPU"
        seen["during"] = (prefs.compute_device_type, [(d.id, d.use) for d in prefs.devices])
    assert seen["during"] == ("CUDA", [("CPU", False), ("CUDA_0", True)])
    assert (prefs.compute_device_type, [(d.id, d.use) for d in prefs.devices]) == (
        "NONE", [("CPU", True), ("CUDA_0", False)])


@pytest.mark.blender
def test_no_gpu_here_is_a_clear_error(blender):
    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.scene import bake

    with pytest.raises(InputError, match="finds no GPU"):
        bake.select_device("GPU")


# --- the COLMAP readers against truncation and random bytes ----------------------------------------------

FUZZ = r"""
import shutil, sys, time, json
from pathlib import Path
import numpy as np
sys.path.insert(0, sys.argv[1])
import extension_package  # noqa: F401
from thermal_twin.thermal_addon.io.colmap import read_model
from thermal_twin.thermal_addon.base.errors import InputError

src, work = Path(sys.argv[2]), Path(sys.argv[3])
rng = np.random.default_rng(0)
outcomes, slowest = {"error": 0, "model": 0}, 0.0

def record_ends(name, data):
    # every record boundary that the size walk would step over, found by cutting the file there
    return sorted(set(np.linspace(0, len(data), 24).astype(int).tolist()))

def case(name, data):
    global slowest
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(src, work)
    (work / name).write_bytes(data)
    t = time.perf_counter()
    try:
        read_model(work)
        outcomes["model"] += 1
    except InputError as exc:
        assert str(work) in str(exc), exc
        outcomes["error"] += 1
    slowest = max(slowest, time.perf_counter() - t)

for name in ("cameras.bin", "images.bin", "points3D.bin", "rigs.bin", "frames.bin"):
    data = (src / name).read_bytes()
    for cut in record_ends(name, data):
        if cut < len(data):
            case(name, data[:cut])
    for k in range(12):
        noisy = bytearray(data)
        at = rng.integers(0, len(data), 8)
        noisy[at[0]:at[0] + 8] = rng.integers(0, 256, 8, np.uint8).tobytes()[: len(data) - at[0]]
        case(name, bytes(noisy))
    case(name, rng.integers(0, 256, len(data), np.uint8).tobytes())
print(json.dumps({"outcomes": outcomes, "slowest_s": slowest}))
"""


def test_colmap_readers_survive_truncation_and_random_bytes(tmp_path):
    """Each of the five binary files cut at 24 places and scrambled 13 ways: every case ends in a
    model or an InputError naming the folder. Run in a child process so that a hang (pycolmap
    looping on a garbled count once took minutes) fails the test instead of stalling the suite."""
    src = TINY / MODEL
    out = subprocess.run([sys.executable, "-c", FUZZ, str(ROOT), str(src), str(tmp_path / "m")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["outcomes"]["error"] >= 5 * 24  # every truncation and every whole-file garbage is refused
    print(result)


@pytest.mark.blender
def test_an_unchanged_rerun_is_up_to_date_and_any_change_bakes_again(baked, capsys):
    """The second run of the same survey into its folder stops at once and touches nothing; an
    edited input image, a changed setting, a missing output file or --force bake again."""
    survey, out, first = baked
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.iterdir() if p.is_file()}
    code, stdout, _ = run(capsys, "bake", survey, "--out", out)
    assert code == 0 and "up to date" in stdout
    assert {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.iterdir() if p.is_file()} == before

    def baked_again(*more):
        code, stdout, err = run(capsys, "bake", survey, "--out", out, *more)
        assert code == 0, err
        return "up to date" not in stdout

    assert baked_again("--force")
    import cv2

    image = survey.parent / "thermal" / "view_02.exr"
    shutil.copy(image, out.parent / "view_02.exr")
    shutil.copy(out.parent / "view_02.exr", image)  # the same bytes again, a new time: still up to date
    assert not baked_again()
    cv2.imwrite(str(image), cv2.imread(str(image), cv2.IMREAD_UNCHANGED) + np.float32(0.5))
    assert baked_again()
    assert not baked_again()
    set_bake(survey, resolution=32)
    assert baked_again()
    (out / "preview.png").unlink()
    assert baked_again()
    assert not baked_again()
