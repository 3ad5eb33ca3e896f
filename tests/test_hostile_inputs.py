"""Hostile inputs, issue 30 part B: every bad input a clear message naming the file (exit 2; a
failure while running exit 1 with one line), never a traceback, never a huge allocation; and a
point twin that paints no point no view sees (checked against ray casts on the exact surfaces)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, TINY, run


def _mesh_twin(folder: Path) -> Path:
    """A georeferenced mesh twin folder written by hand (a 10 m quad with UVs, 4 x 4 textures,
    report.json with the identity georeference in UTM 33N): what `ortho` and `profile` read."""
    import cv2

    folder.mkdir(parents=True)
    (folder / "mesh.obj").write_text("v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\n"
                                     "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    cv2.imwrite(str(folder / "temperature.exr"), np.full((4, 4), 20.0, np.float32))
    cv2.imwrite(str(folder / "views.exr"), np.full((4, 4), 3.0, np.float32))
    report = {"target": "mesh", "mesh": "mesh.obj", "survey": str(folder / "no_survey.toml"),
              "georeference": {"crs": "EPSG:32633", "matrix": np.eye(4).tolist(), "local_offset": [0, 0, 0]}}
    (folder / "report.json").write_text(json.dumps(report))
    return folder


# --- ortho: sizes that overflow, memory, report.json, a full disk -------------------------------------


@pytest.mark.parametrize("extra", [["--gsd", "1e-305", "--bounds", "500000,5000000,500010,5000010"],
                                   ["--gsd", "5e-324"], ["--gsd", "1", "--bounds=-1e308,-1e308,1e308,1e308"]])
def test_ortho_sizes_that_overflow_are_refused(tmp_path, capsys, extra):
    twin = _mesh_twin(tmp_path / "twin")
    code, _, err = run(capsys, "ortho", twin, "--out", tmp_path / "o.tif", *extra)
    assert code == 2 and "too large" in err, err
    assert not (tmp_path / "o.tif").exists()


def test_ortho_is_sized_by_the_memory_it_needs(tmp_path, capsys):
    """21,058 x 18,265 pixels (under the old 400 million pixel limit, 113 s then a MemoryError at
    8 GB) is refused at once, with the memory it would need."""
    import time

    from thermal_twin.thermal_addon.geo.ortho import MEMORY_BUDGET, MOSAIC_BYTES_PER_PIXEL, grid_for

    twin = _mesh_twin(tmp_path / "twin")
    t = time.perf_counter()
    code, _, err = run(capsys, "ortho", twin, "--out", tmp_path / "o.tif", "--gsd", "0.001",
                       "--bounds", f"0,0,{21058 * 0.001 - 1e-7},{18265 * 0.001 - 1e-7}")
    assert code == 2 and "21058 x 18265 pixels" in err and "GiB" in err, err
    assert time.perf_counter() - t < 5.0
    assert MOSAIC_BYTES_PER_PIXEL == 117 and f"{21058 * 18265 * 117 / 2**30:.3g} GiB" in err  # 41.9 GiB
    # the largest grid the budget takes is made; one more row is refused
    side = int(np.sqrt(MEMORY_BUDGET / MOSAIC_BYTES_PER_PIXEL))
    assert grid_for((0, 0, side, side), 1.0).width == side
    from thermal_twin.thermal_addon.base.errors import InputError

    with pytest.raises(InputError, match="too large"):
        grid_for((0, 0, side, side + side // 10), 1.0)


@pytest.mark.parametrize("damage", ["truncated", "binary", "list", "no_matrix", "bad_matrix"])
def test_ortho_on_a_damaged_report_json_names_it(tmp_path, capsys, damage):
    twin = _mesh_twin(tmp_path / "twin")
    report = twin / "report.json"
    text = report.read_text()
    if damage == "truncated":
        report.write_text(text[: len(text) // 2])
    elif damage == "binary":
        report.write_bytes(b"\xff\xfe\x00garbage")
    elif damage == "list":
        report.write_text("[1, 2, 3]")
    else:
        data = json.loads(text)
        if damage == "no_matrix":
            del data["georeference"]["matrix"]
        else:
            data["georeference"]["matrix"] = [[1, 2], [3, "x"]]
        report.write_text(json.dumps(data))
    code, _, err = run(capsys, "ortho", twin, "--gsd", "1", "--out", tmp_path / "o.tif")
    assert code == 2 and str(report) in err, err
    expected = {"truncated": "not valid JSON", "binary": "not UTF-8", "list": "holds a JSON list",
                "no_matrix": "no CRS or no matrix", "bad_matrix": "not a usable 4x4"}[damage]
    assert expected in err, err


def test_profile_on_a_report_that_is_not_json_names_it(tmp_path, capsys):
    twin = _mesh_twin(tmp_path / "twin")
    (twin / "report.json").write_text("<html>not json</html>")
    code, _, err = run(capsys, "profile", twin, "--at", "1,1,0")
    assert code == 2 and str(twin / "report.json") in err and "not valid JSON at line 1, column 1" in err, err


def test_ortho_onto_a_full_disk_names_the_file(tmp_path, capsys, monkeypatch):
    """GDAL's write error is not an OSError: one line naming the file, exit 1, nothing left behind."""
    import rasterio.shutil
    from rasterio._err import CPLE_AppDefinedError

    def full(*args, **kwargs):
        raise CPLE_AppDefinedError(1, 1, "TIFFAppendToStrip:Write error at scanline 0: No space left on device")

    monkeypatch.setattr(rasterio.shutil, "copy", full)
    twin = _mesh_twin(tmp_path / "twin")
    out = tmp_path / "out" / "o.tif"
    out.parent.mkdir()
    code, _, err = run(capsys, "ortho", twin, "--gsd", "1", "--out", out)
    assert code == 1 and "o.tif" in err and "no space left on device" in err.lower(), err
    errors = [line for line in err.splitlines() if line.startswith("error")]
    assert "failed while running" not in err and len(errors) == 1, err
    assert list(out.parent.iterdir()) == []


# --- point clouds: LAZ cut short, a lying LAS header, PLY list properties ------------------------------


def _las(path, n=2000, seed=0):
    import laspy

    rng = np.random.default_rng(seed)
    las = laspy.LasData(laspy.LasHeader(point_format=3, version="1.2"))
    las.x, las.y, las.z = rng.random(n), rng.random(n), rng.random(n)
    las.write(str(path))
    return path


@pytest.mark.parametrize("fraction", [0.02, 0.5, 0.97])
def test_a_laz_cut_short_is_named(tmp_path, fraction):
    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.io.point_clouds import read_cloud

    whole = _las(tmp_path / "whole.laz").read_bytes()
    cut = tmp_path / "cut.laz"
    cut.write_bytes(whole[: int(len(whole) * fraction)])
    with pytest.raises(InputError) as info:
        read_cloud(cut)
    assert str(cut) in str(info.value) and ("LAS/LAZ" in str(info.value) or "cut short" in str(info.value))


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_a_las_header_claiming_4_billion_points_is_refused_before_reading(tmp_path, suffix):
    """The point count (legacy uint32 at byte 107, LAS 1.2) set to 2^32 - 1: laspy would allocate
    146 GB; the count is checked against the file's size first."""
    import struct
    import tracemalloc

    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.io.point_clouds import read_cloud

    path = _las(tmp_path / f"lying{suffix}")
    raw = bytearray(path.read_bytes())
    raw[107:111] = struct.pack("<I", 2**32 - 1)
    path.write_bytes(bytes(raw))
    tracemalloc.start()
    try:
        with pytest.raises(InputError) as info:
            read_cloud(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(path) in str(info.value) and "4,294,967,295 points" in str(info.value)
    assert peak < 50e6  # nothing of the 146 GB was asked for


def test_a_ply_with_a_list_property_bakes_without_it(tmp_path, capsys, blender):
    """A vertex list property is left out with a note; the point twin is written with the rest."""
    from plyfile import PlyData, PlyElement
    from point_surveys import tiny_point_survey

    tiny = ROOT / "sample_scenes" / "tiny" / "pinhole"
    import pycolmap

    model = pycolmap.Reconstruction(str(tiny / "colmap" / "sparse" / "0"))
    xyz = np.array([p.xyz for p in model.points3D.values()], np.float32)
    data = np.empty(len(xyz), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "u2"),
                                     ("tags", object)])
    data["x"], data["y"], data["z"] = xyz.T
    data["intensity"] = np.arange(len(xyz)) % 500
    data["tags"] = [np.array([1, 2, 3], np.uint8)] * len(xyz)
    element = PlyElement.describe(data, "vertex", val_types={"tags": "u1"}, len_types={"tags": "u1"})
    cloud = tmp_path / "cloud.ply"
    PlyData([element]).write(str(cloud))
    survey = tmp_path / "survey.toml"
    survey.write_text(tiny_point_survey(tiny, cloud.as_posix()))
    code, _, err = run(capsys, "bake", survey, "--out", tmp_path / "twin")
    assert code == 0, err
    assert "tags" in err and "lists" in err, err
    vertex = PlyData.read(str(tmp_path / "twin" / "points.ply"))["vertex"].data
    assert "tags" not in vertex.dtype.names and "intensity" in vertex.dtype.names
    assert np.array_equal(np.asarray(vertex["intensity"]), data["intensity"])
    assert len(vertex) == len(xyz)


def test_no_space_left_names_the_output(tmp_path, capsys, monkeypatch):
    """An OSError that names no file (numpy's, OpenCV's writes) names the run's output instead."""
    import errno

    from thermal_twin.thermal_addon.app import ortho_run

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ortho_run, "write_png", full)
    twin = _mesh_twin(tmp_path / "twin")
    out = tmp_path / "o.tif"
    code, _, err = run(capsys, "ortho", twin, "--gsd", "1", "--out", out)
    assert code == 1 and f"error: {out}: No space left on device (while writing this run's outputs there)" in err, err


# --- init: files that are not what their names say, blank images, a link loop --------------------------


def _dji_folder(folder: Path, n=3) -> Path:
    from conftest import dataset

    folder.mkdir(parents=True)
    for src in sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[:n]:
        shutil.copyfile(src, folder / src.name)
    return folder


@pytest.mark.parametrize("case", ["text", "empty", "truncated"])
def test_init_names_a_jpeg_that_is_not_one(tmp_path, capsys, case):
    folder = _dji_folder(tmp_path / "images")
    bad = folder / "DJI_9999_T.JPG"
    if case == "text":
        bad.write_text("this is a note, not a picture\n")
    elif case == "empty":
        bad.write_bytes(b"")
    else:
        whole = next(folder.glob("DJI_2*.JPG")).read_bytes()
        bad.write_bytes(whole[: int(len(whole) * 0.4)])
    code, _, err = run(capsys, "init", folder, "--out", tmp_path / "survey")
    assert code == 2 and str(bad) in err, err
    assert {"text": "not a JPEG: it is text", "empty": "the file is empty", "truncated": "truncated JPEG"}[case] in err
    assert "ordinary 8-bit picture" not in err and "COLMAP" not in err


def test_init_names_float_images_without_a_finite_value(tmp_path, capsys):
    folder = tmp_path / "images"
    folder.mkdir()
    for k in range(3):
        np.save(folder / f"frame_{k}.npy", np.full((32, 40), np.nan if k == 1 else 20.0 + k, np.float32))
    code, _, err = run(capsys, "init", folder, "--out", tmp_path / "survey")
    assert code == 2 and str(folder / "frame_1.npy") in err and "holds no finite value" in err, err
    assert "overlap" not in err


def test_init_lists_only_regular_files(tmp_path):
    """A link loop (a.png -> b.png -> a.png) beside the images: init runs on the images (pycolmap
    aborted with SIGABRT on the loop), here to its own clear refusal of unmatchable noise."""
    import subprocess
    import sys

    import cv2

    folder = tmp_path / "images"
    folder.mkdir()
    rng = np.random.default_rng(3)
    for k in range(3):
        cv2.imwrite(str(folder / f"img_{k}.png"), rng.integers(0, 65535, (48, 64)).astype(np.uint16))
    (folder / "a.png").symlink_to(folder / "b.png")
    (folder / "b.png").symlink_to(folder / "a.png")
    env = dict(__import__("os").environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "thermal_addon", "init", str(folder), "--out", str(tmp_path / "s")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr and "a.png" not in proc.stderr


# --- bakes: a blank image, a flipped mesh, a cloud in another frame -----------------------------------


def _tiny_with_thermal(tmp_path) -> tuple[Path, Path]:
    """The tiny survey with its own copy of the thermal images: (survey.toml, thermal folder)."""
    from conftest import tiny_survey_copy

    thermal = tmp_path / "thermal"
    shutil.copytree(TINY / "thermal", thermal)
    survey = tiny_survey_copy(tmp_path)
    survey.write_text(survey.read_text().replace(f'images = "{(TINY / "thermal").as_posix()}"',
                                                 f'images = "{thermal.as_posix()}"'))
    assert thermal.as_posix() in survey.read_text()
    return survey, thermal


@pytest.mark.blender
def test_a_view_whose_image_is_all_nan_is_named_as_such(tmp_path, capsys, blender):
    import cv2

    survey, thermal = _tiny_with_thermal(tmp_path)
    blank = sorted(thermal.glob("*.exr"))[2]
    shape = cv2.imread(str(blank), cv2.IMREAD_UNCHANGED).shape
    cv2.imwrite(str(blank), np.full(shape, np.nan, np.float32))
    code, _, err = run(capsys, "bake", survey, "--out", tmp_path / "twin")
    assert code == 0, err
    assert f"view {blank.stem}: its image {blank.name} holds no finite value" in err, err
    assert f"view {blank.stem} sees none" not in err


@pytest.mark.blender
def test_a_mesh_facing_away_from_every_camera_says_flipped_normals(tmp_path, capsys, blender):
    survey = tiny_survey_copy_flipped(tmp_path)
    code, _, err = run(capsys, "bake", survey, "--out", tmp_path / "twin")
    assert code == 2 and "the mesh's faces point away from the cameras" in err and "flipped normals?" in err, err
    assert "mesh_flipped.obj" in err


def tiny_survey_copy_flipped(tmp_path) -> Path:
    """The tiny survey over its mesh with every face wound the other way (normals inward)."""
    from conftest import tiny_survey_copy

    lines = []
    for line in (TINY / "mesh.obj").read_text().splitlines():
        if line.startswith("f "):
            line = "f " + " ".join(reversed(line.split()[1:]))
        lines.append(line)
    flipped = tmp_path / "mesh_flipped.obj"
    flipped.write_text("\n".join(lines) + "\n")
    shutil.copyfile(TINY / "mesh.mtl", tmp_path / "mesh.mtl")
    survey = tiny_survey_copy(tmp_path)
    survey.write_text(survey.read_text().replace(f'mesh = "{(TINY / "mesh.obj").as_posix()}"',
                                                 f'mesh = "{flipped.as_posix()}"'))
    assert flipped.as_posix() in survey.read_text()
    return survey


def test_a_utm_cloud_with_a_local_model_says_how_far(tmp_path, capsys):
    """The tiny model's own points moved by a UTM offset (500 km east, 5,400 km north)."""
    import pycolmap
    from plyfile import PlyData, PlyElement
    from point_surveys import tiny_point_survey

    model = pycolmap.Reconstruction(str(TINY / "colmap" / "sparse" / "0"))
    xyz = np.array([p.xyz for p in model.points3D.values()]) + [500_000.0, 5_400_000.0, 0.0]
    data = np.empty(len(xyz), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    data["x"], data["y"], data["z"] = xyz.T
    cloud = tmp_path / "utm.ply"
    PlyData([PlyElement.describe(data, "vertex")]).write(str(cloud))
    survey = tmp_path / "survey.toml"
    survey.write_text(tiny_point_survey(TINY, cloud.as_posix()))
    code, _, err = run(capsys, "bake", survey, "--out", tmp_path / "twin")
    assert code == 2 and str(cloud) in err, err
    distance = float(err.split("lies ")[1].split(" units")[0].replace(",", ""))
    assert distance == pytest.approx(np.hypot(500_000, 5_400_000), rel=0.01)  # 5,423 km, the box gap
    assert "km if in metres" in err and "another frame" in err
    assert not (tmp_path / "twin" / "report.json").exists()


# --- point twins: no point painted that no view sees ---------------------------------------------------


def _occluder_scene():
    """Ground 16 m square; a 2 x 2 x 2.5 m block standing on it; a 3 x 2 m slab 0.2 m thick floating
    1 m above it (a table top); a wall 6 m long, 0.2 m thick and 3 m high. The ground runs on
    under the block and the wall (as a naive scan or sampling of the scene has it)."""
    import trimesh

    parts = [trimesh.Trimesh([[-8, -8, 0], [8, -8, 0], [8, 8, 0], [-8, 8, 0]], [[0, 1, 2], [0, 2, 3]])]
    for centre, extents in (((-3, 0, 1.25), (2, 2, 2.5)), ((3, 1, 1.1), (3, 2, 0.2)), ((0, -4, 1.5), (6, 0.2, 3))):
        box = trimesh.creation.box(extents=extents)
        box.apply_translation(centre)
        on_ground = centre[2] - extents[2] / 2 <= 1e-9
        keep = box.face_normals[:, 2] > -0.5 if on_ground else np.ones(len(box.faces), bool)  # no bottom on the ground
        parts.append(trimesh.Trimesh(box.vertices, box.faces[keep]))
    return trimesh.util.concatenate(parts)


def _look_at(centre, target):
    from thermal_twin.thermal_addon.base.conventions import Rigid3

    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    rotation = np.stack([x, np.cross(z, x), z])  # COLMAP camera: x right, y down, z forward
    return Rigid3(rotation, -rotation @ centre)


def test_a_point_twin_paints_no_point_that_no_view_sees(monkeypatch):
    """A bare cloud (no normals, sampled at random: a scan or photogrammetry cloud has no grid) of
    a scene with occluders, 16 views around it: which views truly see each point comes from rays
    cast with embree against the exact surfaces, in frame by the pinhole matrix (no code of the
    point twin). Once 49 % of the never-seen points got values (ground under the block and the
    wall, the slab's underside: the flat splats' depth tolerance at grazing incidence, and holes
    between discs of the mean spacing), then 13 % with a depth buffer of oriented discs (depths
    compared at pixel centres: at a grazing view half a pixel is more depth than the few
    centimetres the ground under the wall lies behind its face); now exact rays against the discs
    (point_twin.Surfels), which hold the issue's 1 %."""
    from types import SimpleNamespace

    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from thermal_twin.thermal_addon.app import point_bake
    from thermal_twin.thermal_addon.camera.models import Camera
    from thermal_twin.thermal_addon.io.point_clouds import PointCloud

    mesh = _occluder_scene()
    xyz = np.asarray(trimesh.sample.sample_surface(mesh, 120_000, seed=1)[0], np.float64)
    w, h, f = 220, 176, 206.0  # the pixel footprint to point spacing of a 640 x 512 camera on 258,000 points
    camera = Camera("PINHOLE", w, h, (f, f, w / 2, h / 2))
    k_matrix = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    views = []
    for k in range(16):
        a = 2 * np.pi * k / 16
        centre = np.array([11 * np.cos(a), 11 * np.sin(a), 3.0 + 2.5 * (k % 3)])
        views.append(SimpleNamespace(name=f"v{k:02d}", camera=camera, image_path=Path(f"v{k:02d}.exr"),
                                     thermal_from_world=_look_at(centre, np.array([0.0, 0.0, 0.5]))))
    intersector = RayMeshIntersector(mesh)
    truth = np.zeros((len(views), len(xyz)), bool)
    for k, view in enumerate(views):
        pose = view.thermal_from_world
        x_cam = pose.apply(xyz)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (x_cam @ k_matrix.T)[:, :2] / x_cam[:, 2:3]
        rows = np.flatnonzero((x_cam[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h))
        d = xyz[rows] - pose.centre
        dist = np.linalg.norm(d, axis=1)
        _, ray, loc = intersector.intersects_id(np.repeat(pose.centre[None], len(rows), 0), d / dist[:, None],
                                                multiple_hits=False, return_locations=True)
        reached = np.full(len(rows), np.inf)
        reached[ray] = np.linalg.norm(loc - pose.centre, axis=1)
        truth[k, rows] = reached >= dist - 1e-3  # the first hit is the point itself
    monkeypatch.setattr(point_bake, "view_values", lambda survey, view: np.full((h, w), 20.0))
    survey = SimpleNamespace(bake=SimpleNamespace(max_incidence_deg=80.0, edge_margin_px=2.0, lookup="linear"))
    sampled = np.zeros_like(truth)
    names = [v.name for v in views]
    point_bake.bake_points(survey, PointCloud(Path("scene.ply"), xyz), views, on_view=lambda view, seen, idx, value,
                           weight, cos: sampled.__setitem__((names.index(view.name), idx[weight > 0]), True))
    never = ~truth.any(axis=0)
    painted = never & sampled.any(axis=0)
    assert never.sum() > 0.03 * len(xyz)  # 3.6 %: under the block, the wall and the slab
    # a never-seen point farther than its spacing from every seen one: the cloud itself places the
    # boundary no closer than that, so these must be no data
    import cv2

    index = cv2.flann_Index(np.float32(xyz[~never]), {"algorithm": 4})
    gap = np.sqrt(index.knnSearch(np.float32(xyz[never]), 1, params={"checks": -1})[1][:, 0])
    spacing = point_bake.local_spacing(point_bake.neighbours(xyz, point_bake.NEIGHBOURS)[0])[never]
    clear = gap > spacing
    # measured: 0.33 % of these, 0.47 % of all never-seen points (20; 0.52 %, 0.47 % and 0.53 % with
    # seed 2, 3 and 4; 13 % with the oriented depth buffer, 1.55 % with discs to the 6th neighbour
    # whose planes were fitted to all 12 neighbours, with a slack of the spacing along the ray).
    # Of the 20, 12 are ground under the block's and the wall's vertical corners, 6 lie within
    # 1 cm of the occluder's face along the ray, 2 elsewhere under the wall and the block. What
    # closed the rest: planes that most of the neighbours lie on (point_twin.robust_planes: the
    # slab's sides and the wall's ends, 0.2 m strips, stood their discs across them), discs to
    # the 8th neighbour on their plane (DISC_RANK: the holes of this cloud sampled at random) and
    # no slack of the spacing along the ray (the ground within it behind the wall's face). The
    # tiny cube's 797 sparse COLMAP points are 85.8 % seen so (81.6 % before; test_points'
    # blender bake asks for 80 %).
    assert painted[never][clear].mean() <= 0.006, painted[never][clear].mean()
    assert painted.sum() <= 0.01 * never.sum(), painted.sum() / never.sum()
    # what the views see is still sampled: 71.0 % of the true (view, point) pairs (70.6 % before,
    # 70.4 % with the oriented buffer), and fewer samples of what they do not see: 0.009 % (0.028 %
    # before, 0.36 % with the oriented buffer)
    recall = (sampled & truth).sum() / truth.sum()
    wrong = (sampled & ~truth).sum() / sampled.sum()
    assert recall > 0.69 and wrong < 0.001, (recall, wrong)
