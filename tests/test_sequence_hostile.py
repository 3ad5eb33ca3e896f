"""thermal sequence and thermal check under bad input (issue #30's sequence items, #31's check):
each is a clear message naming the sequence and its file, exit code 2, nothing left behind; a
full disk is an error line, not a crash."""

import contextlib
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

from sample_scenes.plate import generate as plate
from thermal_twin.thermal_addon.app.cli import main
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.survey.check import check_survey
from thermal_twin.thermal_addon.survey.schema import load_survey


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plate_hostile")
    plate.generate(folder)
    return folder


def _one_position(sample, folder, frames=None, **entry):
    """A survey of the plate's first position (absolute paths), its frames and keys replaced."""
    head = (sample / "survey.toml").read_text().split("\n[[sequence]]")[0]
    for key in ("colmap/sparse/0", "mesh.obj", "cold"):
        head = head.replace(f'"{key}"', f'"{sample / key}"')
    keys = {"name": "pos_1", "image": "pos_1.png", "frames": str(frames or sample / "sequences" / "pos_1.npy"),
            "frame_rate_hz": plate.RATE_HZ, "flash_time_s": plate.FLASH_S,
            "cold_frame": str(sample / "cold" / "pos_1.exr"), **entry}
    body = "".join(f"{k} = {json.dumps(v)}\n" for k, v in keys.items() if v is not None)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "survey.toml"
    path.write_text(head + "\n[[sequence]]\n" + body)
    return path


def _cli(args, capsys):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(args)
    return code, capsys.readouterr().err


def test_a_frame_stack_of_strings_is_refused_by_its_dtype(sample, tmp_path, capsys):
    np.save(tmp_path / "words.npy", np.full((5, 128, 160), "abc"))
    survey = _one_position(sample, tmp_path, tmp_path / "words.npy")
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and "words.npy" in err and "<U3" in err and "integers or floats" in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()


def test_zero_frames_are_named_as_such(sample, tmp_path, capsys):
    np.save(tmp_path / "empty.npy", np.zeros((0, 128, 160), np.float32))
    survey = _one_position(sample, tmp_path, tmp_path / "empty.npy")
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and "empty.npy" in err and "holds no frames" in err and "shape" not in err


def test_a_bad_key_inside_a_sequence_table_has_its_line(sample, tmp_path):
    survey = _one_position(sample, tmp_path)
    text = survey.read_text() + '\n[[sequence]]\nname = "pos_2"\nimage = "pos_2.png"\nfram = "x.npy"\n'
    survey.write_text(text)
    line = text.splitlines().index('fram = "x.npy"') + 1
    with pytest.raises(InputError, match=rf"line {line}: unknown key 'sequence.fram'"):
        load_survey(survey)


@pytest.mark.blender
def test_frames_that_are_no_data_after_the_flash_are_an_error_naming_the_position(sample, tmp_path, capsys):
    frames = np.load(sample / "sequences" / "pos_1.npy")
    frames[3:] = np.nan  # the camera's NaN no-data from the flash on
    np.save(tmp_path / "blind.npy", frames)
    survey = _one_position(sample, tmp_path, tmp_path / "blind.npy")
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and "'pos_1'" in err and "blind.npy" in err and "no texel has a finite" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.blender
def test_errors_name_the_sequence_not_the_cache(sample, tmp_path, capsys):
    """Five frames: too few after the flash for TSR; the message names the position and its
    frames, not out/cache/sequence_<hash>.h5."""
    np.save(tmp_path / "short.npy", np.load(sample / "sequences" / "pos_1.npy", mmap_mode="r")[:5])
    survey = _one_position(sample, tmp_path, tmp_path / "short.npy")
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and "'pos_1'" in err and "short.npy" in err and "frames after the flash" in err
    assert "cache" not in err and ".h5" not in err


@pytest.mark.blender
def test_a_mesh_without_materials_needs_no_components(sample, tmp_path, capsys):
    """[components] source = 'materials' is the default; a sequence maps onto texels and needs none."""
    text = (sample / "mesh.obj").read_text().splitlines()
    (tmp_path / "bare.obj").write_text("\n".join(ln for ln in text if not ln.startswith(("mtllib", "usemtl"))))
    survey = _one_position(sample, tmp_path)
    survey.write_text(survey.read_text().replace(f'"{sample / "mesh.obj"}"', f'"{tmp_path / "bare.obj"}"'))
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out")], capsys)
    assert code == 0, err
    assert json.loads((tmp_path / "out" / "report.json").read_text())["positions"][0]["seen_texels"] > 10000


FULL_DISK = """
import resource, signal, sys
sys.path.insert(0, {root!r})
import extension_package
from thermal_twin.thermal_addon.app.cli import main
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG, as on a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, (4 << 20, 4 << 20))
sys.exit(main(["sequence", {survey!r}, "--out", {out!r}]))
"""


@pytest.mark.blender
def test_a_full_disk_while_storing_the_frames_is_an_error_not_a_crash(sample, tmp_path):
    """Files limited to 4 MB (the stack is 24 MB): HDF5 used to crash the process (a segmentation
    fault as the exception unwound); now one error line, no partial stack, no folder left."""
    survey = _one_position(sample, tmp_path)
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-c", FULL_DISK.format(root=str(ROOT), survey=str(survey), out=str(out))],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert run.returncode == 1, (run.returncode, run.stderr[-2000:])
    assert "File too large" in run.stderr and "Traceback" not in run.stderr
    assert not out.exists() or not any(p.name.endswith(".partial") for p in out.rglob("*"))
    assert not out.exists()


def test_check_lists_every_sequence_problem_at_once(sample, tmp_path):
    """A timestamps file of 49 rows for 300 frames, a missing cold frame and a zero quaternion:
    thermal check names all three (each with its file), where it used to say ok."""
    (tmp_path / "times.csv").write_text("t\n" + "\n".join(f"{0.04 * k:.2f}" for k in range(49)) + "\n")
    survey = _one_position(sample, tmp_path, frame_rate_hz=None, timestamps=str(tmp_path / "times.csv"))
    cam = plate.CAMERA
    survey.write_text(survey.read_text().replace("[bake]", f'[thermal.camera]\nmodel = "{cam.model}"\nwidth = '
                                                 f'{cam.width}\nheight = {cam.height}\nparams = {list(cam.params)}\n\n'
                                                 "[bake]")
                      + '\n[[sequence]]\nname = "pos_2"\npose = [0.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3]\n'
                      f'frames = "{sample / "sequences" / "pos_2.npy"}"\nframe_rate_hz = 25.0\n'
                      f'cold_frame = "{tmp_path / "no_such_cold.exr"}"\n')
    _, problems, _ = check_survey(survey)
    text = "\n".join(problems)
    assert "49 timestamps for 300 frames" in text and str(tmp_path / "times.csv") in text
    assert "no_such_cold.exr" in text and "not found" in text
    assert "'pos_2': pose has a zero quaternion" in text
    assert len(problems) == 3, problems


def test_check_says_ok_for_the_plate_and_a_pose_only_survey(sample, tmp_path):
    _, problems, _ = check_survey(sample / "survey.toml")
    assert problems == []
    os.link(sample / "mesh.obj", tmp_path / "mesh.obj")
    cam = plate.CAMERA
    (tmp_path / "survey.toml").write_text(
        f'[reconstruction]\nmesh = "mesh.obj"\n\n[thermal]\nvalues = "celsius"\n\n[thermal.camera]\nmodel = '
        f'"{cam.model}"\nwidth = {cam.width}\nheight = {cam.height}\nparams = {list(cam.params)}\n\n[[sequence]]\n'
        f'name = "p"\npose = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0]\nframes = "{sample / "sequences" / "pos_1.npy"}"\n'
        f'frame_rate_hz = 25.0\nflash_time_s = 0.1\n')
    survey, problems, _ = check_survey(tmp_path / "survey.toml")
    assert survey.colmap is None and problems == []


def test_lockin_without_a_modulation_frequency_is_named(sample, tmp_path, capsys):
    survey = _one_position(sample, tmp_path)
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out"), "--process", "lockin"], capsys)
    assert code == 2 and "modulation_frequency_hz" in err and "pos_1" in err and not (tmp_path / "out").exists()


@pytest.mark.blender
def test_a_modulated_plate_maps_lockin_phase_that_orders_the_depths(sample, tmp_path, capsys):
    """Lock-in end to end: the plate heated at 0.05 Hz (diffusion length 1.6 mm) for 8 periods,
    each pixel's surface response the 1D thermal wave's over its delamination (coth((1 + i) L / mu)
    / (1 + i)) on the mean heating's sqrt(t) rise, with the plate's noise. The survey's
    modulation_frequency_hz makes lockin the process; the fused phase lag at each defect seen is
    the analytic one within 0.01 rad and the lags order the depths (pos_1 sees 0.6, 1.0 and 2.0 mm)."""
    import cmath

    from sample_scenes import kit

    f, rate, seconds = 0.05, 5.0, 160.0
    mu = (2 * plate.ALPHA / (2 * np.pi * f)) ** 0.5

    def response(depth):
        r = np.ones(np.shape(depth), complex) / (1 + 1j)
        finite = np.isfinite(depth)
        r[finite] = 1 / np.tanh((1 + 1j) * np.asarray(depth)[finite] / mu) / (1 + 1j)
        return r

    centre, target = plate.POSITIONS["pos_1"]
    s, z = plate.cast(kit.look_at(centre, plate.surface_point(*target)), plate.CAMERA)
    hit = np.isfinite(s)
    r = response(plate.defect_depth(s[hit], z[hit]))
    t = np.arange(int(seconds * rate)) / rate
    rng = np.random.default_rng(2)
    frames = np.lib.format.open_memmap(tmp_path / "lockin.npy", "w+", np.float32, (len(t),) + s.shape)
    base = np.full(s.shape, 19.0)
    base[hit] = plate.ambient(s[hit], z[hit])
    for k, tk in enumerate(t):
        frame = base.copy()
        frame[hit] += 0.3 * np.sqrt(tk) + 0.5 * np.abs(r) * np.cos(2 * np.pi * f * tk - (-np.angle(r)))
        frames[k] = frame + rng.normal(0, plate.NOISE_C, s.shape)
    frames.flush()
    np.save(tmp_path / "cold.npy", base.astype(np.float32))
    survey = _one_position(sample, tmp_path, tmp_path / "lockin.npy", frame_rate_hz=rate, flash_time_s=0.0,
                           cold_frame=str(tmp_path / "cold.npy"), modulation_frequency_hz=f)
    survey.write_text(survey.read_text().replace("[thermography]\n", "[thermography]\nresolution = 128\n"))
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out"), "--json"], capsys)
    assert code == 0, err
    from thermal_twin.thermal_addon.io import outputs

    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["processes"] == ["lockin"] and report["maps"]["lockin_phase"]["unit"] == "rad"
    phase = outputs.read_exr(tmp_path / "out" / "lockin_phase.exr")
    res = phase.shape[0]
    texels = np.flatnonzero(np.isfinite(phase.reshape(-1)))
    import test_sequence

    xyz = test_sequence._texel_positions(None, texels, res)
    seen = {}
    for ds, dz, radius, depth in plate.DEFECTS.values():
        near = np.linalg.norm(xyz - plate.surface_point(ds, dz), axis=1) < radius / 2
        if near.sum() >= 10:
            seen[depth] = float(np.median(phase.reshape(-1)[texels[near]]))
    assert len(seen) >= 2, seen
    for depth, lag in seen.items():
        want = -cmath.phase(response(np.array([depth]))[0])
        assert abs(lag - want) < 0.01, (depth, lag, want)  # here 0.001 to 0.0025 rad
    lags = [seen[d] for d in sorted(seen)]
    assert lags == sorted(lags, reverse=True)  # shallower lags more


@pytest.mark.blender
def test_the_sound_area_can_be_a_component(sample, tmp_path, capsys):
    """sound_area = "sound_zone", a material of the mesh (arc -0.35 to -0.05 m, 0.15 to 0.6 m up):
    pos_1's reference comes from that component's texels (as many as its stack has there, by the
    texture's own UV layout), the shallow defect beside it is still found, and the scene keeps no
    component rows. A name that is no component is named."""
    lines = (sample / "mesh.obj").read_text().splitlines()
    faces = [ln for ln in lines if ln.startswith("f ")]
    ns = plate.GRID[0]
    zone = [26 <= k % ns < 38 and 5 <= k // ns < 20 for k in range(len(faces))]
    head = [ln for ln in lines if not ln.startswith(("f ", "usemtl"))]
    body = (["usemtl laminate"] + [f for f, z in zip(faces, zone) if not z]
            + ["usemtl sound_zone"] + [f for f, z in zip(faces, zone) if z])
    (tmp_path / "mesh.obj").write_text("\n".join(head + body) + "\n")
    (tmp_path / "mesh.mtl").write_text("newmtl laminate\nKd 0.5 0.5 0.5\nnewmtl sound_zone\nKd 0.4 0.4 0.4\n")
    survey = _one_position(sample, tmp_path)
    text = survey.read_text().replace(f'"{sample / "mesh.obj"}"', f'"{tmp_path / "mesh.obj"}"')
    survey.write_text(text.replace("[thermography]\n", '[thermography]\nsound_area = "sound_zone"\nresolution = 128\n'))
    import bpy

    rows = len(bpy.context.scene.thermal.components) if hasattr(bpy.context.scene, "thermal") else 0
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out")], capsys)
    assert code == 0, err
    assert len(bpy.context.scene.thermal.components) == rows
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    import test_sequence

    from thermal_twin.thermal_addon.sequences.frames import Stack

    with Stack(tmp_path / "out" / "pos_1.h5") as stack:
        xyz = test_sequence._texel_positions(None, stack.texels, 128)
    s = plate.RADIUS * np.arctan2(xyz[:, 0], xyz[:, 1])
    inside = (s > -0.35) & (s < -0.05) & (xyz[:, 2] > 0.15) & (xyz[:, 2] < 0.6)
    assert report["positions"][0]["sound_texels"] == pytest.approx(int(inside.sum()), rel=0.05)
    shallow = plate.surface_point(*plate.DEFECTS["shallow"][:2])
    assert min(np.linalg.norm(np.array(d["centroid"]) - shallow) for d in report["defects"]["tsr_d2_max"]) < 0.07
    survey.write_text(survey.read_text().replace('"sound_zone"', '"no_such_part"'))
    code, err = _cli(["sequence", str(survey), "--out", str(tmp_path / "out2")], capsys)
    assert code == 2 and "no_such_part" in err and "sound_zone" in err
