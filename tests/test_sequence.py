"""thermal sequence on the plate sample (sample_scenes/plate): frames mapped onto the twin against
the analytic truth, the four delaminations found by TSR and PPT where they are, ordered by depth,
the stack kept for a rerun, and bad sequences named."""

import contextlib
import io
import json
import math

import numpy as np
import pytest
from conftest import ROOT

from sample_scenes.plate import generate as plate
from thermal_twin.thermal_addon.app.cli import main
from thermal_twin.thermal_addon.bake.projection import decode_samples, prepared_image, project_view, view_taps
from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.camera.models import Camera
from thermal_twin.thermal_addon.io import outputs
from thermal_twin.thermal_addon.io.thermal_images import read_thermal
from thermal_twin.thermal_addon.sequences.frames import Stack


def _cli(args):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(args + ["--json"])
    text = buf.getvalue()
    # in-process, Blender's own reports of the texel bake reach this buffer before the summary
    return code, (json.loads(text[text.index("{\n"):]) if code == 0 else None)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plate")
    plate.generate(folder)
    code, report = _cli(["sequence", str(folder / "survey.toml"), "--out", str(folder / "out")])
    assert code == 0
    return folder, report


def _surface_coordinates(xyz):
    """(s, z) on the panel of points of the twin (the generator's parametrisation, inverted)."""
    return plate.RADIUS * np.arctan2(xyz[:, 0], xyz[:, 1]), xyz[:, 2]


def test_taps_give_exactly_the_bake_of_each_frame():
    """A position's mapping applied to a frame equals the projection engine's bake of that frame
    (prepared image, visibility, edge weights, decode): the linearity the mapping rests on."""
    rng = np.random.default_rng(2)
    camera = Camera("OPENCV", 64, 48, (50.0, 51.0, 32.2, 23.9, -0.2, 0.05, 0.001, -0.002))
    pose = Rigid3(np.eye(3), np.array([0.0, 0.0, 2.0]))
    xy = rng.uniform(-0.8, 0.8, (3000, 2))
    positions = np.column_stack([xy, np.zeros(len(xy))])
    normals = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    depth = np.full((48, 64), 2.0)  # a flat wall 2 m ahead fills the frame (visibility is all on)
    weights = rng.uniform(0.2, 1.0, (48, 64))
    weights[:, :3] = 0.0  # an edge-weight band, as an occlusion edge makes
    valid = np.ones((48, 64), bool)
    taps = view_taps(camera, pose, positions, normals, weights, valid, depth, lambda o, d: np.full(len(o), np.inf),
                     0.1)
    frames = rng.normal(20.0, 2.0, (3, 48, 64))
    mapped = taps.apply(frames).T
    for k, frame in enumerate(frames):
        px = project_view(camera, pose, positions, normals, prepared_image(frame, weights), depth,
                          lambda o, d: np.full(len(o), np.inf))

        class View:
            thermal_from_world = pose
            name = "v"

        _, _, idx, value, weight, _ = decode_samples(View, px, positions, normals, 0.1)
        assert np.array_equal(idx, taps.texels)
        assert np.max(np.abs(mapped[:, k] - value)) < 1e-5  # the prepared image is float32, as Blender's
        assert np.max(np.abs(taps.weight - weight)) < 1e-6


@pytest.mark.blender
def test_mapped_frames_match_the_truth(run):
    """Every position's texel-by-time stack against the analytic temperature of each texel at each
    frame time: RMSE <= 0.03 C over interior texels (2 cm from a defect's edge and the rim)."""
    folder, report = run
    assert [p["frames"] for p in report["positions"]] == [plate.FRAMES] * 4
    tex = outputs.read_exr(folder / "out" / "tsr_d2_max.exr")  # any map: its texels are the twin's
    for name in plate.POSITIONS:
        with Stack(folder / "out" / f"{name}.h5") as stack:
            texels, values, times = stack.texels, stack.values(), stack.times
        assert values.shape == (plate.FRAMES, len(texels)) and values.dtype == np.float32
        values = values.T
        assert np.allclose(times, np.arange(plate.FRAMES) / plate.RATE_HZ - plate.FLASH_S)
        xyz = _texel_positions(folder, texels, tex.shape[0])
        s, z = _surface_coordinates(xyz)
        edge = np.full(len(s), np.inf)
        for ds, dz, r, _ in plate.DEFECTS.values():
            edge = np.minimum(edge, np.abs(np.hypot(s - ds, z - dz) - r))
        interior = (edge > 0.02) & (np.abs(s) < plate.HALF_ARC - 0.03) & (z > 0.03) & (z < plate.HEIGHT - 0.03)
        truth = plate.truth_frames(s[interior], z[interior], times + plate.FLASH_S).T
        rmse = float(np.sqrt(np.mean((values[interior] - truth) ** 2)))
        assert interior.sum() > 10000 and rmse <= 0.03, (name, rmse)  # here about 0.013 C


def _texel_positions(folder, texels, resolution):
    """The 3D point of each texel (Blender row order index) from the mesh's UV chart, inverted
    analytically: u along the arc, v up (sample_scenes/plate/generate.write_mesh)."""
    margin = 4 / plate.TEXTURE
    span = 1 - 2 * margin
    col, row = texels % resolution, texels // resolution
    u, v = (col + 0.5) / resolution, (row + 0.5) / resolution
    s = (u - margin) / span * 2 * plate.HALF_ARC - plate.HALF_ARC
    z = (v - margin) / (span * plate.HEIGHT / (2 * plate.HALF_ARC)) * plate.HEIGHT
    # the mesh is a polygon of 80 segments along the arc: the texel lies on its chord, not the circle
    theta = s / plate.RADIUS
    step = 2 * plate.HALF_ARC / plate.RADIUS / plate.GRID[0]
    k = np.clip(np.floor((theta + plate.HALF_ARC / plate.RADIUS) / step), 0, plate.GRID[0] - 1)
    t0 = -plate.HALF_ARC / plate.RADIUS + k * step
    a = (theta - t0) / step
    p0 = np.column_stack([np.sin(t0), np.cos(t0)]) * plate.RADIUS
    p1 = np.column_stack([np.sin(t0 + step), np.cos(t0 + step)]) * plate.RADIUS
    xy = p0 + a[:, None] * (p1 - p0)
    return np.column_stack([xy, z])


@pytest.mark.blender
def test_every_defect_is_found_where_it_is_and_ordered_by_depth(run):
    folder, report = run
    truth = json.loads((folder / "truth.json").read_text())["defects"]
    phase = min((m for m in report["defects"] if m.startswith("ppt_phase_")), key=lambda m: float(m[10:-2]))
    for name in ("tsr_d2_max", phase):
        found = report["defects"][name]
        assert len(found) == len(truth), (name, [d["centroid"] for d in found])  # no false detections
        for defect in truth.values():
            # the centroid of the region on the twin's (faceted) surface, within one defect radius
            dist = [np.linalg.norm(np.array(d["centroid"]) - defect["centre"]) for d in found]
            assert min(dist) < defect["radius_m"], (name, defect, min(dist))
    found = report["defects"]["tsr_d2_max"]
    by_depth = sorted(truth.values(), key=lambda d: d["depth_m"])
    times = [min(found, key=lambda d: np.linalg.norm(np.array(d["centroid"]) - t["centre"]))["tsr_d2_time_s"]
             for t in by_depth]
    # the TSR peak time grows with the depth (as its square, for the exact curve: 0.36 : 1 : 2.25 : 4;
    # here 0.18, 0.58, 1.98 and 3.87 s, an order-5 fit's bias on top)
    assert times == sorted(times) and times[0] < times[-1] / 5


@pytest.mark.blender
def test_a_coarser_texture_finds_the_same_four(run):
    """At 128^2 (texels of 1.6 cm): the same four defects and nothing else. Texels one position
    sees are noisier than those four average; each group is judged by its own sigma."""
    folder, _ = run
    code, coarse = _cli(["sequence", str(folder / "survey.toml"), "--out", str(folder / "coarse"),
                         "--resolution", "128"])
    assert code == 0
    truth = json.loads((folder / "truth.json").read_text())["defects"]
    for name, found in coarse["defects"].items():
        assert len(found) == 4, name
    for defect in truth.values():
        dist = [np.linalg.norm(np.array(d["centroid"]) - defect["centre"]) for d in coarse["defects"]["tsr_d2_max"]]
        assert min(dist) < defect["radius_m"]


@pytest.mark.blender
def test_a_rerun_maps_nothing_again(run):
    folder, first = run
    before = {p.name: p.read_bytes() for p in (folder / "out").glob("*.h5")}
    code, again = _cli(["sequence", str(folder / "survey.toml"), "--out", str(folder / "out")])
    assert code == 0 and all(p["cached"] for p in again["positions"])
    assert {p.name: p.read_bytes() for p in (folder / "out").glob("*.h5")} == before
    # the maps are processed again from the same stacks: the same regions (BLAS may sum in another
    # order from one run to the next, so floats are compared to 1e-9, not bit for bit)
    assert again["defects"].keys() == first["defects"].keys()
    for name, regions in first["defects"].items():
        assert [r["texels"] for r in again["defects"][name]] == [r["texels"] for r in regions]
        for a, b in zip(again["defects"][name], regions):
            assert np.allclose(a["centroid"], b["centroid"], rtol=1e-9) and a["peak_z"] == pytest.approx(b["peak_z"])


@pytest.mark.blender
def test_bad_sequences_are_named(run, tmp_path, capsys):
    folder, _ = run
    text = (folder / "survey.toml").read_text()
    for key in ("colmap/sparse/0", "mesh.obj", "cold"):
        text = text.replace(f'"{key}"', f'"{folder / key}"')
    text = text.replace('"sequences/', f'"{folder}/sequences/').replace('"cold/', f'"{folder}/cold/')
    # frames of different sizes: a folder whose third frame is smaller
    frames = tmp_path / "frames"
    frames.mkdir()
    stack = np.load(folder / "sequences" / "pos_1.npy", mmap_mode="r")
    for k in range(12):
        np.save(frames / f"f{k:03d}.npy", np.asarray(stack[k])[: (100 if k == 2 else None)])
    bad = text.replace(f'"{folder}/sequences/pos_1.npy"', f'"{frames}"', 1)
    (tmp_path / "sizes.toml").write_text(bad)
    assert _cli(["sequence", str(tmp_path / "sizes.toml"), "--out", str(tmp_path / "o1")])[0] == 2
    err = capsys.readouterr().err
    assert "f002.npy" in err and "frame 2" in err and "one size" in err
    # timestamps that go backwards
    (tmp_path / "times.csv").write_text("t\n" + "\n".join(str(v) for v in [0.0, 0.04, 0.08, 0.06] +
                                                          [0.1 + 0.04 * k for k in range(296)]) + "\n")
    bad = text.replace("frame_rate_hz = 25.0", f'timestamps = "{tmp_path / "times.csv"}"', 1)
    (tmp_path / "times.toml").write_text(bad)
    assert _cli(["sequence", str(tmp_path / "times.toml"), "--out", str(tmp_path / "o2")])[0] == 2
    err = capsys.readouterr().err
    assert "times.csv" in err and "backwards" in err and "frame 3" in err
    # a sequence without a pose
    bad = text.replace('image = "pos_2.png"\n', "", 1)
    (tmp_path / "pose.toml").write_text(bad)
    assert _cli(["sequence", str(tmp_path / "pose.toml"), "--out", str(tmp_path / "o3")])[0] == 2
    err = capsys.readouterr().err
    assert "pose.toml" in err and "'pos_2' has no pose" in err
    assert not any((tmp_path / o).exists() for o in ("o1", "o2", "o3"))  # nothing half made


def test_the_plate_survey_is_committed_without_its_frames():
    """The plate's small files are in the repository; its frame stacks are written on demand."""
    here = ROOT / "sample_scenes" / "plate"
    assert (here / "survey.toml").is_file() and (here / "cold" / "pos_1.exr").is_file()
    assert len(json.loads((here / "truth.json").read_text())["defects"]) == 4


@pytest.mark.blender
def test_blender_scrubs_the_frames_on_the_twin(run, blender):
    """Add Sequence Twin, then the timeline: the review image holds the frame's rise (or the frame,
    or a map) at every texel the position sees; Snapshot keeps it; the Point Profile of a defect
    draws its curves."""
    bpy = blender
    folder, report = run
    out = folder / "out"
    assert bpy.ops.thermal.add_sequence_twin(directory=str(out)) == {"FINISHED"}
    scene = bpy.context.scene
    s = scene.thermal
    assert [p.name for p in s.sequence_positions] == list(plate.POSITIONS)
    assert scene.frame_end == plate.FRAMES - 1 and scene.render.fps == int(plate.RATE_HZ)
    from thermal_twin.thermal_addon.scene.sequence_view import SEQUENCE_IMAGE

    def shown():
        image = bpy.data.images[SEQUENCE_IMAGE]
        w, h = image.size
        px = np.empty(w * h * 4, np.float32)
        image.pixels.foreach_get(px)
        return px.reshape(-1, 4)[:, 0]

    with Stack(out / "pos_2.h5") as stack:
        texels, values, cold = stack.texels, stack.values(100)[0], stack.cold
    s.sequence_position = 1
    scene.frame_set(100)
    assert np.allclose(shown()[texels], values - cold, atol=1e-5)  # the rise (the default)
    s.sequence_display = "FRAME"
    assert np.allclose(shown()[texels], values, atol=1e-4)
    assert "pos_2 frame 100" in s.last_result
    s.sequence_display = "MAP"
    s.sequence_map = "tsr_d2_max"
    texture = outputs.read_exr(out / "tsr_d2_max.exr").ravel()
    assert np.allclose(shown(), np.nan_to_num(texture, nan=np.nan), atol=1e-6, equal_nan=True)
    assert bpy.ops.thermal.sequence_snapshot() == {"FINISHED"}
    snap = next(i for i in bpy.data.images if i.name.startswith("Snapshot tsr_d2_max"))
    assert snap.packed_file is not None and tuple(snap.size) == (256, 256)
    # the curve at the shallow defect's centre: every position that sees it, rising above the reference
    bpy.context.view_layer.objects.active = next(o for o in scene.objects if o.get("thermal_sequence_folder"))
    centre = json.loads((folder / "truth.json").read_text())["defects"]["shallow"]["centre"]
    assert bpy.ops.thermal.point_profile(location=centre) == {"FINISHED"}
    from thermal_twin.thermal_addon.scene.point_profile import CHART_IMAGE
    from thermal_twin.thermal_addon.scene.sequence_view import profile_sequence

    assert CHART_IMAGE in bpy.data.images
    curves = profile_sequence(scene, bpy.context.view_layer.objects.active, centre)
    for c in curves.values():
        late = c["times"] > 2.0
        assert np.median(c["rise"][late] - c["reference"][late]) > 0.5  # the defect holds its heat


@pytest.mark.blender
def test_undo_and_redo_show_the_frame_the_timeline_is_on(run, blender):
    """Add Sequence Twin, scrub to frame 100 and show the frame (a property edit, an undo step):
    Undo goes back to the twin as added (frame 0's rise), Redo to frame 100's values, each in the
    sequence image, never the pixels of another frame or a blank."""
    from thermal_twin.thermal_addon.scene.sequence_view import SEQUENCE_IMAGE

    bpy = blender
    folder, _ = run
    out = folder / "out"
    bpy.ops.ed.undo_push(message="initial")
    assert bpy.ops.thermal.add_sequence_twin(directory=str(out)) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Add Sequence Twin")

    def shown():
        image = bpy.data.images[SEQUENCE_IMAGE]
        px = np.empty(len(image.pixels), np.float32)
        image.pixels.foreach_get(px)
        return px.reshape(-1, 4)[:, 0]

    with Stack(out / "pos_1.h5") as stack:
        texels, cold = stack.texels, stack.cold
        first, later = stack.values(0)[0], stack.values(100)[0]
    assert np.allclose(shown()[texels], first - cold, atol=1e-5)
    bpy.context.scene.frame_set(100)  # scrubbing: no undo step of its own
    bpy.context.scene.thermal.sequence_display = "FRAME"
    bpy.ops.ed.undo_push(message="Display")  # the UI pushes one after a property edit
    assert np.allclose(shown()[texels], later, atol=1e-4)
    assert bpy.ops.ed.undo() == {"FINISHED"}
    assert bpy.context.scene.frame_current == 0 and bpy.context.scene.thermal.sequence_display == "RISE"
    assert np.allclose(shown()[texels], first - cold, atol=1e-5)
    assert bpy.ops.ed.redo() == {"FINISHED"}
    assert bpy.context.scene.frame_current == 100 and bpy.context.scene.thermal.sequence_display == "FRAME"
    assert np.allclose(shown()[texels], later, atol=1e-4)


@pytest.mark.blender
def test_blender_maps_the_survey_sequences_and_leaves_the_scene_alone(run, blender, tmp_path):
    """Map Thermography Sequences: the command line's job from the Sequence panel; the survey's
    scaffolding (COLMAP cameras, projectors, the mesh it maps onto) does not stay in the scene."""
    bpy = blender
    folder, report = run
    scene = bpy.context.scene
    scene.thermal.survey_path = str(folder / "survey.toml")
    before = {o.name for o in bpy.data.objects}
    assert bpy.ops.thermal.map_sequences(out=str(tmp_path / "mapped")) == {"FINISHED"}
    added = {o.name for o in bpy.data.objects} - before
    assert len(added) == 1 and bpy.data.objects[next(iter(added))].get("thermal_sequence_folder")
    assert len(scene.thermal.sequence_positions) == 4
    mapped = json.loads((tmp_path / "mapped" / "report.json").read_text())
    assert {k: len(v) for k, v in mapped["defects"].items()} == {k: len(v) for k, v in report["defects"].items()}


SLOPE, INTERCEPT = 0.01, -10.0  # a camera's known line: temperature_c = 0.01 raw - 10 (raw about 3000 counts)
# sound laminate between the defects: arc -0.35 to -0.05 m, 0.15 to 0.6 m up (the twin's x, y, z)
SOUND_BOX = [2 * math.sin(-0.35 / 2), 1.9, 0.15, 2 * math.sin(-0.05 / 2), 2.01, 0.6]


def _absolute(folder, text=None):
    """The plate survey's text with every path made absolute (a survey written elsewhere)."""
    text = (folder / "survey.toml").read_text() if text is None else text
    for key in ("colmap/sparse/0", "mesh.obj", "cold"):
        text = text.replace(f'"{key}"', f'"{folder / key}"')
    return text.replace('"sequences/', f'"{folder}/sequences/').replace('"cold/', f'"{folder}/cold/')


def _posed_survey(plate_folder, folder):
    """What a new user writes: explicit poses and [thermal.camera] (no COLMAP model, no thermal
    images), raw counts with a known line in [radiometry], an OBJ without materials."""
    from sample_scenes import kit

    folder.mkdir(parents=True, exist_ok=True)
    obj = [ln for ln in (plate_folder / "mesh.obj").read_text().splitlines()
           if not ln.startswith(("mtllib", "usemtl"))]
    (folder / "part.obj").write_text("\n".join(obj) + "\n")
    cam = plate.CAMERA
    text = (f'name = "posed plate"\n\n[reconstruction]\nmesh = "part.obj"\n\n[thermal]\nvalues = "raw"\n\n'
            f'[thermal.camera]\nmodel = "{cam.model}"\nwidth = {cam.width}\nheight = {cam.height}\n'
            f'params = {list(cam.params)}\n\n[radiometry]\nslope = {SLOPE}\nintercept = {INTERCEPT}\n\n'
            f'[bake]\nresolution = {plate.TEXTURE}\nmax_incidence_deg = 75\nedge_margin_px = 1\n\n'
            f'[thermography]\ntsr_order = 7\nppt_frequencies_hz = [0.17, 0.33, 0.5]\nsound_area = {SOUND_BOX}\n')
    for name, (centre, target) in plate.POSITIONS.items():
        pose = kit.look_at(centre, plate.surface_point(*target))
        raw = (np.load(plate_folder / "sequences" / f"{name}.npy") - INTERCEPT) / SLOPE
        np.save(folder / f"{name}_raw.npy", raw.astype(np.float32))
        cold = (read_thermal(plate_folder / "cold" / f"{name}.exr") - INTERCEPT) / SLOPE
        np.save(folder / f"{name}_cold.npy", cold.astype(np.float32))
        qt = [float(v) for v in pose.quaternion_wxyz] + [float(v) for v in pose.translation]
        text += (f'\n[[sequence]]\nname = "{name}"\npose = {qt}\n'
                 f'frames = "{name}_raw.npy"\nframe_rate_hz = {plate.RATE_HZ}\nflash_time_s = {plate.FLASH_S}\n'
                 f'cold_frame = "{name}_cold.npy"\n')
    (folder / "survey.toml").write_text(text)
    return folder / "survey.toml"


@pytest.fixture(scope="module")
def posed(run, tmp_path_factory):
    folder, _ = run
    survey = _posed_survey(folder, tmp_path_factory.mktemp("posed"))
    code, report = _cli(["sequence", str(survey), "--out", str(survey.parent / "out")])
    assert code == 0
    return survey.parent, report


@pytest.mark.blender
def test_a_survey_of_explicit_poses_runs_without_a_colmap_model(run, posed):
    """No [reconstruction] colmap, no [thermal] images, no materials: the same four defects at
    their true centres as the COLMAP route finds. Its sound reference is the sound_area box, in
    the positions that see it (pos_1 and pos_3 look at that part of the panel)."""
    folder, _ = run
    out, report = posed
    assert not (out / "colmap").exists()
    sound = {p["name"]: p["sound_texels"] for p in report["positions"]}
    assert sound["pos_1"] > 1000 and sound["pos_3"] > 1000, sound
    truth = json.loads((folder / "truth.json").read_text())["defects"]
    found = report["defects"]["tsr_d2_max"]
    assert len(found) == 4
    for defect in truth.values():
        assert min(np.linalg.norm(np.array(d["centroid"]) - defect["centre"]) for d in found) < defect["radius_m"]


def _core_median(out, name, defect, resolution):
    """A map's median over the texels within half a defect's radius of its centre."""
    tex = outputs.read_exr(out / f"{name}.exr").reshape(-1)
    texels = np.flatnonzero(np.isfinite(tex))
    xyz = _texel_positions(out, texels, resolution)
    near = np.linalg.norm(xyz - defect["centre"], axis=1) < defect["radius_m"] / 2
    return float(np.median(tex[texels[near]]))


@pytest.mark.blender
def test_raw_counts_with_a_known_line_give_degrees_c(run, posed):
    """[radiometry] slope and intercept turn the raw counts into degrees C, as the bake does: the
    peak contrast over each defect within 2 % of the analytic plate's (over an adiabatic
    delamination the contrast grows to the record's end: rise(t_end, L) - rise(t_end, inf); the
    TSR reconstruction at the last frame is what the map holds). This survey fits TSR of order 7:
    order 5's own bias at the end of the record is 2.4 % for the deepest delamination on the exact
    1D curve, a property of the fit and not of the units (the plate's survey, order 5, is 0.7 to
    2.0 % off; this one 0.2 to 1.6 %). Raw counts gave 100 times the contrast."""
    folder, _ = run
    out, report = posed
    assert report["unit"] == "C" and report["maps"]["peak_contrast_c"]["unit"] == "C"
    truth = json.loads((folder / "truth.json").read_text())["defects"]
    t_end = (plate.FRAMES - 1) / plate.RATE_HZ - plate.FLASH_S
    for name, defect in truth.items():
        want = float(plate.rise(t_end, defect["depth_m"]) - plate.rise(t_end, np.inf))
        got = _core_median(out / "out", "peak_contrast_c", defect, report["resolution"])
        assert abs(got - want) <= 0.02 * want, (name, got, want)


@pytest.mark.blender
def test_a_damaged_cached_stack_is_mapped_again(run, tmp_path, capsys):
    """A cached stack cut short (a full disk, a copy interrupted) used to fail every rerun with
    h5py's "Unable to synchronously open file (truncated file ...)" naming no file; now that
    position is mapped again and the run gives the same defects."""
    import filecmp
    import shutil

    folder, first = run
    out = tmp_path / "out"
    shutil.copytree(folder / "out", out)  # the copies are files of their own (not the run's hard links)
    damaged = next(p for p in (out / "cache").glob("*.h5") if filecmp.cmp(p, out / "pos_2.h5", shallow=False))
    with open(damaged, "r+b") as f:
        f.truncate(damaged.stat().st_size // 3)
    capsys.readouterr()
    code, again = _cli(["sequence", str(folder / "survey.toml"), "--out", str(out)])
    assert code == 0
    assert [p["cached"] for p in again["positions"]] == [True, False, True, True]
    err = capsys.readouterr().err
    assert "pos_2: the cached stack is damaged, mapping it again" in err
    # one progress count for the whole processing (the ETA is the run's, not restarted per position)
    counts = [tuple(map(int, ln.split()[1].rstrip(",").split("/"))) for ln in err.splitlines()
              if ln.startswith("processing: ")]
    assert len(counts) > 4 and len({total for _, total in counts}) == 1
    assert [d for d, _ in counts] == sorted(d for d, _ in counts) and counts[-1][0] == counts[-1][1]
    assert {k: len(v) for k, v in again["defects"].items()} == {k: len(v) for k, v in first["defects"].items()}
    with Stack(out / "pos_2.h5") as stack:
        assert stack.count == plate.FRAMES


def _first_position(folder, path, resolution_line=True):
    """The plate survey with its first position only (absolute paths)."""
    text = _absolute(folder).split("\n[[sequence]]")
    head = text[0] if resolution_line else text[0].replace(f"resolution = {plate.TEXTURE}\n", "")
    path.write_text(head + "\n[[sequence]]" + text[1])
    return path


@pytest.mark.blender
def test_the_stack_at_1024_is_a_fraction_of_the_texel_stack(run, tmp_path):
    """At 1024^2 one position's 300 frames were stored as a texel-by-time stack of float32
    (frames x texels seen x 4 bytes: 373 MB for its 311,000 texels); the frames once and each
    texel's four taps are at most a fifth of that (here 42 MB, 0.11 of it)."""
    folder, _ = run
    survey = _first_position(folder, tmp_path / "one.toml")
    code, report = _cli(["sequence", str(survey), "--out", str(tmp_path / "big"), "--resolution", "1024",
                         "--process", "tsr"])
    assert code == 0
    p = report["positions"][0]
    texel_stack = plate.FRAMES * p["seen_texels"] * 4
    assert p["seen_texels"] > 250_000
    assert p["stack_bytes"] == (tmp_path / "big" / "pos_1.h5").stat().st_size
    assert p["stack_bytes"] <= texel_stack / 5, (p["stack_bytes"], texel_stack)


@pytest.mark.blender
def test_the_texture_size_follows_the_frames_footprint(run, tmp_path):
    """No resolution in the survey: the texture is chosen so that a texel is about a pixel of the
    position on the part. The generator's own ray cast gives the pixels' footprint (the spacing of
    neighbouring pixels' points on the panel); the chosen texel is at most that, and more than
    half of it (the size is rounded up to a power of two)."""
    folder, _ = run
    survey = _first_position(folder, tmp_path / "auto.toml", resolution_line=False)
    code, report = _cli(["sequence", str(survey), "--out", str(tmp_path / "auto"), "--process", "tsr"])
    assert code == 0
    from sample_scenes import kit

    centre, target = plate.POSITIONS["pos_1"]
    s, z = plate.cast(kit.look_at(centre, plate.surface_point(*target)), plate.CAMERA)
    step = np.hypot(np.diff(s, axis=1), np.diff(z, axis=1))
    footprint = float(np.nanmedian(step))
    margin = 4 / plate.TEXTURE
    texel = 2 * plate.HALF_ARC / ((1 - 2 * margin) * report["resolution"])  # the chart's u spans the arc
    assert footprint / 2 < texel <= footprint, (report["resolution"], texel, footprint)


@pytest.mark.blender
def test_a_defect_deeper_than_the_record_is_said_to_be(run, tmp_path):
    """The plate's first 2.6 s only: the deepest delamination's TSR peak (3.2 s on the exact
    curve) lies beyond the record, and its report says so instead of giving a time inside it as
    a depth; the shallow one's (0.3 s) is a time inside the record, without the note."""
    folder, _ = run
    text = _absolute(folder)
    for name in plate.POSITIONS:
        frames = np.load(folder / "sequences" / f"{name}.npy", mmap_mode="r")[:65]
        np.save(tmp_path / f"{name}.npy", frames)
        text = text.replace(f'"{folder}/sequences/{name}.npy"', f'"{tmp_path / name}.npy"')
    (tmp_path / "short.toml").write_text(text)
    code, report = _cli(["sequence", str(tmp_path / "short.toml"), "--out", str(tmp_path / "out"), "--process",
                         "tsr"])
    assert code == 0
    truth = json.loads((folder / "truth.json").read_text())["defects"]
    found = report["defects"]["tsr_d2_max"]

    def nearest(defect):
        return min(found, key=lambda d: np.linalg.norm(np.array(d["centroid"]) - defect["centre"]))

    deepest, shallow = nearest(truth["deepest"]), nearest(truth["shallow"])
    assert np.linalg.norm(np.array(deepest["centroid"]) - truth["deepest"]["centre"]) < truth["deepest"]["radius_m"]
    assert deepest.get("tsr_peak_at_record_end") and "deeper than this record can tell" in deepest["depth_note"]
    assert "depth_note" not in shallow and shallow["tsr_d2_time_s"] < 1.0
