"""Nothing lost, nothing silent (issue 30, part A): valid inputs that crashed, output folders that
held the survey's own files, outputs damaged behind the run key's back, runs that shared a folder,
and settings that only failed after the work was done.

Each test works on a private copy of the tiny pinhole survey (8 views, degrees C) and fails
without its fix.
"""

import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import MODEL, ROOT, TINY, run


def cli(*argv, timeout=300):
    """The CLI in a fresh process (nothing registered by the test session's add-on)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENCV_IO_ENABLE_OPENEXR="1")
    return subprocess.run([sys.executable, "-m", "thermal_addon", *map(str, argv)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def add_to(survey, table, text):
    """Insert lines at the top of a survey's [table]."""
    body = survey.read_text()
    assert f"[{table}]\n" in body
    survey.write_text(body.replace(f"[{table}]\n", f"[{table}]\n{text}\n", 1))


def _tiny_twin(tiny, twin, capsys):
    """The tiny survey copy baked at 64^2 into twin: (its survey file, twin)."""
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace("resolution = 256", "resolution = 64"))
    assert run(capsys, "bake", survey, "--out", twin)[0] == 0
    return survey, twin


# --- 1. a point twin from the COLMAP sparse points, beside a mesh -----------------------------------


@pytest.mark.parametrize("engine", ["cameralight", "projection"])
def test_a_point_twin_of_the_sparse_points_bakes_in_a_fresh_process(tiny, tmp_path, engine):
    import pycolmap

    add_to(tiny / "survey.toml", "bake", 'target = "points"')
    out = tmp_path / "out"
    proc = cli("bake", tiny / "survey.toml", "--out", out, "--engine", engine)
    assert proc.returncode == 0, proc.stderr
    points = pycolmap.Reconstruction(str(tiny / MODEL)).num_points3D()
    assert f"point twin: {points} points from the COLMAP model's sparse points, 8 views" in proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["points"]["count"] == points
    assert (out / "thermal_twin.blend").stat().st_size > 10_000


# --- 3. an output folder that holds the survey's inputs -----------------------------------------------


def snapshot(folder):
    """Every file under `folder` with its bytes: what must come through a refused run unchanged."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.blender
@pytest.mark.parametrize("command", ["bake", "validate"])
@pytest.mark.parametrize("where", ["the survey's folder", "above it", "the images folder"])
def test_an_output_folder_holding_the_surveys_inputs_is_refused(tiny, tmp_path, capsys, command, where):
    # the case: a PLY mesh beside the survey (deleted by the swap) and the OBJ (overwritten)
    shutil.copyfile(tiny / "mesh.obj", tiny / "mesh.ply")
    out = {"the survey's folder": tiny, "above it": tmp_path, "the images folder": tiny / "thermal"}[where]
    before = snapshot(tmp_path)
    code, _, err = run(capsys, command, tiny / "survey.toml", "--out", out)
    assert code == 2, err
    said = {"the survey's folder": f"holds {tiny}/", "above it": f"holds {tiny}/",
            "the images folder": f"is {tiny / 'thermal'}, an input of this run"}[where]
    assert f"{out}: the output folder {said}" in err
    assert snapshot(tmp_path) == before  # nothing written, nothing removed


@pytest.mark.blender
def test_report_into_a_folder_holding_the_twin_or_the_survey_is_refused(tiny, tmp_path, capsys):
    survey, twin = _tiny_twin(tiny, tmp_path / "twin", capsys)
    before = snapshot(tmp_path)
    for out in (tmp_path, tiny):
        code, _, err = run(capsys, "report", twin, "--survey", survey, "--out", out)
        assert code == 2 and f"{out}: the output folder holds" in err
    assert snapshot(tmp_path) == before
    assert run(capsys, "report", twin, "--survey", survey)[0] == 0  # into the twin itself: what report is for


@pytest.mark.blender
def test_a_sequence_into_its_surveys_folder_is_refused(tmp_path, capsys):
    from sample_scenes.plate import generate as plate

    folder = tmp_path / "plate"
    plate.generate(folder)
    before = snapshot(folder)
    code, _, err = run(capsys, "sequence", folder / "survey.toml", "--out", folder)
    assert code == 2 and f"{folder}: the output folder holds {folder}/" in err and "an input of this run" in err
    assert snapshot(folder) == before


# --- 6. an output damaged behind the run key's back ----------------------------------------------------


@pytest.mark.blender
@pytest.mark.parametrize("damage", ["cut to 200 bytes", "one byte changed"])  # (deleted: test_hostile.py)
def test_a_damaged_output_is_baked_again_not_up_to_date(tiny, tmp_path, capsys, damage):
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace("resolution = 256", "resolution = 64"))
    out = tmp_path / "out"
    assert run(capsys, "bake", survey, "--out", out)[0] == 0
    first = (out / "temperature.exr").read_bytes()
    (out / ".staging.killed").mkdir()  # what a run killed before its swap leaves
    (out / ".staging.killed" / "temperature.exr").write_bytes(first)
    code, said, _ = run(capsys, "bake", survey, "--out", out)
    assert code == 0 and "up to date" in said  # untouched: nothing to do
    assert not (out / ".staging.killed").exists()  # but the killed run's leftovers are gone
    exr = out / "temperature.exr"
    if damage == "cut to 200 bytes":
        exr.write_bytes(first[:200])
    else:  # the same size: only the digest tells
        exr.write_bytes(first[:-1] + bytes([first[-1] ^ 1]))
    code, said, _ = run(capsys, "bake", survey, "--out", out)
    assert code == 0 and "up to date" not in said and "outputs in" in said
    assert exr.read_bytes() == first  # the same run again: the same bytes (the views from the cache)
    manifest = json.loads((out / ".thermal_outputs.json").read_text())
    assert manifest["digests"]["temperature.exr"]["size"] == len(first)
    assert manifest["digests"]["temperature.exr"]["sha256"] == __import__("hashlib").sha256(first).hexdigest()


# --- 7. two runs into one folder ---------------------------------------------------------------------

HOLD = """
import sys, time
sys.path.insert(0, sys.argv[1])
import extension_package
extension_package.load()
from pathlib import Path
from thermal_twin.thermal_addon.io.outputs import output_lock
with output_lock(Path(sys.argv[2])):
    print("held", flush=True)
    time.sleep(120)
"""


def hold_folder(folder):
    """Another process holding `folder` as its output folder, as a running bake does."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(ROOT), str(folder), "thermal", "bake", "other.toml"],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


@pytest.mark.blender
def test_a_second_run_into_a_held_folder_is_refused_naming_the_run(tiny, tmp_path, capsys):
    import signal

    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace("resolution = 256", "resolution = 64"))
    out = tmp_path / "out"
    holder = hold_folder(out)
    try:
        for command in ("bake", "validate"):
            code, _, err = run(capsys, command, survey, "--out", out)
            assert code == 2, err
            assert f"{out}: another run is writing into this folder (pid {holder.pid}" in err and "other.toml" in err
        assert os.listdir(out) == [".thermal_lock"]  # the refused runs wrote nothing
    finally:
        holder.send_signal(signal.SIGKILL)  # killed: its lock file stays, its lock goes with it
        holder.wait()
    assert (out / ".thermal_lock").exists()
    code, said, err = run(capsys, "bake", survey, "--out", out)
    assert code == 0 and "outputs in" in said, err
    assert not (out / ".thermal_lock").exists() and (out / "temperature.exr").is_file()


def test_a_run_that_fails_leaves_no_folder_its_lock_made(tmp_path):
    from thermal_twin.thermal_addon.io.outputs import output_lock

    out = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError, match="the run failed"):
        with output_lock(out):
            assert (out / ".thermal_lock").is_file()
            with output_lock(out):  # the same process again (a fuse's bake): no deadlock
                pass
            raise RuntimeError("the run failed")
    assert not (tmp_path / "new").exists()


# --- 5. ortho's files: all or nothing ------------------------------------------------------------------

ORTHO_SET = ("ortho.tif", "ortho.png", "ortho.pgw", "ortho.prj", "ortho_legend.png")


def _previous_set(folder):
    folder.mkdir(parents=True, exist_ok=True)
    for name in ORTHO_SET:
        (folder / name).write_text(f"previous {name}")
    return snapshot(folder)


def test_a_set_of_files_whose_swap_fails_leaves_the_previous_set(tmp_path, monkeypatch):
    import errno

    from thermal_twin.thermal_addon.io import outputs

    folder = tmp_path / "mosaic"
    before = _previous_set(folder)
    real_replace = os.replace

    def full_disk_at_the_third(src, dst):  # the new third file's rename fails (once)
        if str(dst) == str(folder / ORTHO_SET[2]) and ".previous" not in str(src):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real_replace(src, dst)

    with pytest.raises(OSError, match="No space"):
        with outputs.staged_files([folder / n for n in ORTHO_SET]) as tmp:
            for path in tmp.values():
                path.write_text("new")
            monkeypatch.setattr(outputs.os, "replace", full_disk_at_the_third)
    monkeypatch.undo()
    assert snapshot(folder) == before and len(os.listdir(folder)) == len(ORTHO_SET)  # and no staging folder


def test_a_folder_in_the_set_appearing_while_it_is_made_leaves_the_previous_set(tmp_path):
    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.io import outputs

    folder = tmp_path / "mosaic"
    before = _previous_set(folder)
    with pytest.raises(InputError, match="ortho.pgw: is a folder"):
        with outputs.staged_files([folder / n for n in ORTHO_SET]) as tmp:
            for path in tmp.values():
                path.write_text("new")
            (folder / "ortho.pgw").unlink()
            (folder / "ortho.pgw").mkdir()
    (folder / "ortho.pgw").rmdir()
    (folder / "ortho.pgw").write_text("previous ortho.pgw")
    assert snapshot(folder) == before and len(os.listdir(folder)) == len(ORTHO_SET)


@pytest.mark.blender
def test_ortho_whose_png_is_a_folder_writes_nothing_and_keeps_the_previous_set(tmp_path, capsys):
    from conftest import tiny_survey_copy
    from test_georeference import TRUTH

    tiny_survey_copy(tmp_path, f'\n[georeference]\ncrs = "EPSG:32633"\ntransform = {TRUTH.matrix().tolist()}\n')
    survey = tmp_path / "survey.toml"
    survey.write_text(survey.read_text().replace("resolution = 256", "resolution = 64"))
    assert run(capsys, "bake", survey, "--out", tmp_path / "twin", "--engine", "projection")[0] == 0
    mosaic = tmp_path / "mosaic"
    before = _previous_set(mosaic)
    (mosaic / "ortho.png").unlink()
    (mosaic / "ortho.png").mkdir()
    before.pop("ortho.png")
    code, _, err = run(capsys, "ortho", tmp_path / "twin", "--gsd", "0.05", "--out", mosaic / "ortho.tif")
    assert code == 2 and f"{mosaic / 'ortho.png'}: is a folder" in err
    assert snapshot(mosaic) == before and sorted(os.listdir(mosaic)) == sorted(ORTHO_SET)
    (mosaic / "ortho.png").rmdir()
    code, _, err = run(capsys, "ortho", tmp_path / "twin", "--gsd", "0.05", "--out", mosaic / "ortho.tif")
    assert code == 2 and f"{mosaic / 'ortho.tif'}: is there already: --force replaces it" in err  # a user's set
    assert snapshot(mosaic) == before
    code, _, err = run(capsys, "ortho", tmp_path / "twin", "--gsd", "0.05", "--out", mosaic / "ortho.tif", "--force")
    assert code == 0, err
    assert sorted(os.listdir(mosaic)) == sorted(ORTHO_SET)
    assert all((mosaic / n).read_bytes()[:8] != b"previous" for n in ORTHO_SET)  # the whole new set


# --- 6. validate with nothing to compare -------------------------------------------------------------


@pytest.mark.blender
@pytest.mark.parametrize("min_views, said", [
    (8, "a held-out view is predicted by the twin of the other 7 views"),  # refused before the bake
    (7, "no pixel of the held-out views (view_00, view_04, view_07) was compared"),  # none seen by all 7 others
])
def test_validate_that_compares_no_pixel_is_an_error(tiny, tmp_path, capsys, min_views, said):
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace("resolution = 256", f"resolution = 64\nmin_views = {min_views}"))
    out = tmp_path / "out"
    code, _, err = run(capsys, "validate", survey, "--out", out, "--holdout", "3", "--no-cache")
    assert code == 2 and f"{survey}: " in err and said in err and f"min_views = {min_views}" in err
    assert not out.exists()  # no figures of NaN, no twin


# --- 6. profile far away, and a negative first coordinate ------------------------------------------


@pytest.mark.blender
@pytest.mark.parametrize("target", ["mesh", "points"])
def test_profile_refuses_points_far_from_the_twin_and_takes_negative_coordinates(tiny, tmp_path, capsys, target):
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace("resolution = 256", "resolution = 64"))
    if target == "points":
        add_to(survey, "bake", 'target = "points"')
    twin = tmp_path / "twin"
    assert run(capsys, "bake", survey, "--out", twin, "--engine", "projection")[0] == 0
    for at in ("1e300,0,0", "1e160,1e160,0", "0,0,400"):  # the tiny scene spans a few metres
        code, _, err = run(capsys, "profile", twin, "--at", at)
        assert code == 2 and "--at" in err and "lies" in err and "at most 10 times" in err, (at, err)
    code, said, err = run(capsys, "profile", twin, "--at", "-0.4,0,1.3", "--json")  # not --at=-0.4,...
    assert code == 0, err
    found = json.loads(said[said.index("{"):])
    assert found["at"] == [-0.4, 0.0, 1.3]
    if target == "mesh":  # the cube's top face (z = 1, |x|, |y| <= 0.5) is the nearest surface: 0.3 below
        assert found["point"] == pytest.approx([-0.4, 0.0, 1.0], abs=1e-9)
        assert found["distance"] == pytest.approx(0.3, abs=1e-9)
    else:  # the nearest sparse point, by an independent search
        import numpy as np
        import pycolmap

        xyz = np.array([p.xyz for p in pycolmap.Reconstruction(str(tiny / MODEL)).points3D.values()])
        nearest = xyz[np.argmin(np.linalg.norm(xyz - [-0.4, 0.0, 1.3], axis=1))]
        assert found["point"] == pytest.approx(nearest.tolist(), abs=1e-6)


# --- 4. init on folders whose names TOML must escape ---------------------------------------------------

ODD_NAMES = ['we"ird', "back\\slash", 'both\\"', "new\nline", "tab\there", "trailing\\", "bell\x07 and \x7f",
             "é ü 中 ''' \"\"\" #no comment"]


@pytest.mark.parametrize("value", ODD_NAMES + ["", "plain"])
def test_toml_strings_read_back_as_written(value):
    import tomllib

    from thermal_twin.thermal_addon.survey.write import toml_string

    assert tomllib.loads(f"key = {toml_string(value)}  # a comment\n") == {"key": value}


@pytest.mark.parametrize("odd", ['we"ird', "back\\slash", "new\nline", "tab\tand \"both\\\""])
def test_init_on_an_oddly_named_folder_writes_a_survey_that_reads_back(tmp_path, capsys, odd):
    import tomllib

    base = tmp_path / odd
    images = base / f"flight {odd}"
    shutil.copytree(TINY / "thermal", images)
    shutil.copytree(TINY / "colmap", base / "colmap")
    shutil.copyfile(TINY / "mesh.obj", base / "mesh.obj")
    out = base / "survey"
    code, said, err = run(capsys, "init", images, "--out", out, "--colmap", base / MODEL, "--mesh", base / "mesh.obj")
    assert code == 0 and "checked: ok" in said, err
    survey = tomllib.loads((out / "survey.toml").read_text())
    assert survey["name"] == f"flight {odd}"
    assert survey["reconstruction"]["colmap"] == (base / MODEL).resolve().as_posix()
    assert survey["reconstruction"]["mesh"] == (base / "mesh.obj").resolve().as_posix()
    assert survey["thermal"]["images"] == images.resolve().as_posix()
    assert run(capsys, "check", out / "survey.toml")[0] == 0


# --- 2. a mesh without materials -------------------------------------------------------------------------


@pytest.mark.blender
@pytest.mark.parametrize("suffix", [".ply", ".stl"])
def test_a_mesh_without_materials_is_one_component_with_a_note(tiny, tmp_path, capsys, suffix):
    import trimesh

    mesh = trimesh.load(str(tiny / "mesh.obj"), force="mesh", process=False)
    mesh.visual = trimesh.visual.ColorVisuals(mesh)  # geometry only, as photogrammetry tools write it
    mesh.export(str(tiny / f"scan{suffix}"))
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace('mesh = "mesh.obj"', f'mesh = "scan{suffix}"')
                      .replace("resolution = 256", "resolution = 64"))
    out = tmp_path / "out"
    code, _, err = run(capsys, "bake", survey, "--out", out, "--engine", "projection")
    assert code == 0, err
    note = f"{tiny / f'scan{suffix}'}: the mesh has no materials, so it is one component, 'scan'"
    assert f"warning: {note}" in err
    report = json.loads((out / "report.json").read_text())
    assert any(w.startswith(note) for w in report["warnings"])
    assert list(report["components"]) == ["scan"]
    area = trimesh.load(str(tiny / f"scan{suffix}"), force="mesh").area  # the mesh's own area, by trimesh
    assert report["components"]["scan"]["area_m2"] == pytest.approx(area, rel=1e-4)


# --- 8. harmonising in capture time, without capture times ---------------------------------------------


@pytest.mark.blender
@pytest.mark.parametrize("mode", ["shading", "smooth"])
def test_predicting_in_time_without_capture_times_is_refused_before_the_bake(tiny, tmp_path, capsys, mode):
    """Only a view the bake does not hold needs a capture time (its offset is predicted from its
    neighbours' at that time): check warns, validate refuses before its first view, and a bake
    goes ahead (tests/test_harmonise_untimed.py checks what it estimates)."""
    survey = tiny / "survey.toml"
    add_to(survey, "thermal", f'harmonise = "{mode}"')
    said = (f"[thermal] harmonise = '{mode}' needs each thermal image's capture time (EXIF DateTimeOriginal, or "
            f"[thermal] capture_times = a CSV of name, seconds), and 8 of 8 have none: view_00.exr, view_01.exr")
    code, _, err = run(capsys, "check", survey)
    assert code == 0 and f"warning: {said}" in err
    assert "(3 more) in " + str(tiny / "thermal") in err and "thermal validate refuses" in err
    code, _, err = run(capsys, "validate", survey, "--out", tmp_path / "validate")
    assert code == 2 and f"{survey}: {said}" in err and "bake views" not in err  # refused before the first view
    assert not (tmp_path / "validate").exists()


def test_reconstruct_into_its_images_folder_is_refused(tiny, capsys):
    before = snapshot(tiny)
    for out in (tiny / "thermal", tiny):
        code, _, err = run(capsys, "reconstruct", tiny / "thermal", "--out", out)
        assert code == 2 and f"{out}: the output folder" in err and str(tiny / "thermal") in err
    assert snapshot(tiny) == before


@pytest.mark.blender
def test_fuse_into_the_surveys_folder_is_refused_before_gathering(tiny, tmp_path, capsys):
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text().replace("resolution = 256", "resolution = 64"))
    assert run(capsys, "bake", survey, "--out", tmp_path / "a", "--views", "0:8", "--cache-only")[0] == 0
    before = snapshot(tiny)
    code, _, err = run(capsys, "fuse", tmp_path / "a", "--out", tiny)  # the survey named by the shard
    assert code == 2 and f"{tiny}: the output folder holds {tiny}/" in err
    assert snapshot(tiny) == before and not (tiny / "cache").exists()


def test_a_bake_into_a_folder_holding_files_of_its_outputs_names_refuses_and_keeps_them(tiny, tmp_path):
    """A folder no run of ours wrote, with the user's own preview.png and report.html (names a twin
    writes): the bake is refused before its scene is built, naming the file, and the folder is as
    it was (a stranger's run replaced both without a word)."""
    folder = tmp_path / "my folder"
    folder.mkdir()
    mine = {"preview.png": b"my own picture", "report.html": b"<p>my own report</p>", "notes.txt": b"keep"}
    for name, body in mine.items():
        (folder / name).write_bytes(body)
    out = cli("bake", tiny / "survey.toml", "--out", folder, "--resolution", "64")
    assert out.returncode == 2, out.stderr
    assert "preview.png" in out.stderr and "no earlier run wrote" in out.stderr and "Traceback" not in out.stderr
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == mine


def test_the_swap_replaces_only_what_an_earlier_run_wrote(tmp_path):
    """staged_outputs: the previous run's files are replaced or removed; a user's file of a name the
    run writes is refused before the run writes (replaces) and at the swap (a name it made), and
    a user's file of another name stays."""
    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.io import outputs

    out = tmp_path / "twin"
    with outputs.staged_outputs(out, replaces=("a.txt", "b.txt")) as stage:
        (stage / "a.txt").write_text("run 1")
        (stage / "b.txt").write_text("run 1")
    (out / "mine.txt").write_text("mine")
    with outputs.staged_outputs(out, replaces=("a.txt", "b.txt")) as stage:  # b.txt not written this time
        (stage / "a.txt").write_text("run 2")
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["a.txt", "mine.txt"]
    assert (out / "a.txt").read_text() == "run 2"
    (out / "b.txt").write_text("the user's b")
    with pytest.raises(InputError, match="b.txt: holds b.txt, which no earlier run wrote"):
        with outputs.staged_outputs(out, replaces=("a.txt", "b.txt")):
            pytest.fail("the run must be refused before it writes")
    with pytest.raises(InputError, match="mine.txt: holds mine.txt, which no earlier run wrote"):
        with outputs.staged_outputs(out) as stage:  # a name the run made, not declared up front
            (stage / "mine.txt").write_text("run 3")
    assert (out / "mine.txt").read_text() == "mine" and (out / "b.txt").read_text() == "the user's b"
    assert (out / "a.txt").read_text() == "run 2"


@pytest.mark.blender
def test_export_replaces_a_file_only_with_force_and_never_the_twins_or_its_inputs(tiny, tmp_path, capsys):
    """export wrote over whatever FILE named: a user's file, the twin's own report.json (every
    command on the twin then failed), the survey file it was baked from."""
    survey, twin = _tiny_twin(tiny, tmp_path / "twin", capsys)
    mine = tmp_path / "mine.csv"
    mine.write_text("my own table")
    code, _, err = run(capsys, "export", twin, "--format", "csv", "--out", mine)
    assert code == 2 and f"{mine}: is there already: --force replaces it" in err
    assert mine.read_text() == "my own table"
    assert run(capsys, "export", twin, "--format", "csv", "--out", mine, "--force")[0] == 0
    assert mine.read_text().startswith("component")  # the twin's table now, as asked
    kept = {p: p.read_bytes() for p in (twin / "report.json", survey, tiny / "thermal" / "view_00.exr")}
    for target, said in ((twin / "report.json", "a file of the twin"), (survey, "an input of its survey"),
                         (tiny / "thermal" / "view_00.exr", f"inside {(tiny / 'thermal').resolve()}"),
                         (twin / "projectors" / "x.glb", "inside")):
        code, _, err = run(capsys, "export", twin, "--format", "ifc", "--out", target, "--force")
        assert code == 2 and f"{target}: is" in err and said in err, err
    assert {p: p.read_bytes() for p in kept} == kept
    code, _, err = run(capsys, "export", twin, "--format", "glb", "--out", tmp_path, "--force")
    assert code == 2 and f"{tmp_path}: is a folder" in err


@pytest.mark.blender
def test_a_rebake_keeps_a_users_file_inside_the_projectors_folder(tiny, tmp_path, capsys):
    """The projectors' folder is replaced whole by a rebake: a file of the user's in it was deleted."""
    survey, twin = _tiny_twin(tiny, tmp_path / "twin", capsys)
    notes = twin / "projectors" / "my_notes.txt"
    notes.write_text("mine")
    code, _, err = run(capsys, "bake", survey, "--out", twin, "--force")
    assert code == 2 and f"{twin / 'projectors'}: holds my_notes.txt, which no earlier run wrote" in err
    assert notes.read_text() == "mine"
    notes.unlink()
    assert run(capsys, "bake", survey, "--out", twin, "--force")[0] == 0


@pytest.mark.blender
def test_validate_refuses_a_users_validation_json_before_the_bake(tiny, tmp_path, capsys):
    """Refused only at the swap before, after the held-out work, with a cache folder left behind."""
    survey = tiny / "survey.toml"
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "validation.json").write_text('{"mine": true}')
    code, _, err = run(capsys, "validate", survey, "--holdout", "2", "--out", folder, "--resolution", "64")
    assert code == 2 and f"{folder / 'validation.json'}: holds validation.json, which no earlier run wrote" in err
    assert sorted(p.name for p in folder.iterdir()) == ["validation.json"]
    assert (folder / "validation.json").read_text() == '{"mine": true}'


def test_a_users_file_named_incomplete_is_refused_not_deleted(tmp_path):
    """INCOMPLETE marks a swap under way; a user's own file of that name was deleted by the swap."""
    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.io import outputs

    out = tmp_path / "mine"
    out.mkdir()
    (out / "INCOMPLETE").write_text("my list of things to finish")
    with pytest.raises(InputError, match="INCOMPLETE: holds INCOMPLETE, which no run of ours wrote"):
        with outputs.staged_outputs(out) as stage:
            (stage / "a.txt").write_text("run")
    assert (out / "INCOMPLETE").read_text() == "my list of things to finish" and not (out / "a.txt").exists()
