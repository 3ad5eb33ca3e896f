"""Point twins: the facade as a cloud (no mesh, no normals) against its per-point truth, the balcony
hiding the wall behind it (by the truth's own ray casting), LAS in and out, and clouds that are not."""

import json

import numpy as np
import pytest
from conftest import ROOT

from thermal_twin.thermal_addon.app.cli import main

SPACING = 0.02  # the test's cloud: 2 cm on the wall (the sample's 1 cm takes four times as long)


@pytest.fixture(scope="module")
def facade_cloud(tmp_path_factory):
    from sample_scenes.facade_points.generate import generate

    out = tmp_path_factory.mktemp("facade_points")
    generate(out, SPACING)
    return out


def _bake(survey, out, *extra):
    return main(["bake", str(survey), "--out", str(out), *extra])


@pytest.fixture(scope="module")
def facade_twin(facade_cloud, tmp_path_factory):
    """The point twin of the whole cloud, baked once: the test of its accuracy and the shard test
    (which compares its shards' fusion with it) ran the same bake each."""
    out = tmp_path_factory.mktemp("facade_point_twin") / "twin"
    assert _bake(facade_cloud / "survey.toml", out) == 0
    return out


@pytest.mark.blender
def test_point_twin_of_the_facade_against_its_truth(facade_cloud, facade_twin, blender):
    from plyfile import PlyData

    out = facade_twin
    vertex = PlyData.read(str(out / "points.ply"))["vertex"].data
    truth = np.load(facade_cloud / "truth.npz")
    assert len(vertex) == len(truth["temperature_c"])
    t, views, std = (np.asarray(vertex[k], np.float64) for k in ("temperature_c", "views", "std_c"))
    assert {"raw", "x", "y", "z"} <= set(vertex.dtype.names)  # raw counts kept beside degrees C
    ok = (views >= 3) & truth["interior"] & np.isfinite(t)
    e = t[ok] - truth["temperature_c"][ok]
    assert ok.sum() > 0.7 * len(t)
    assert np.sqrt(np.mean(e**2)) <= 0.05  # measured 0.018 C at 1 cm (README)
    assert np.isfinite(std[views >= 2]).all()
    report = json.loads((out / "report.json").read_text())
    assert report["target"] == "points" and report["points"]["normals"] == "estimated"
    assert report["points"]["median_spacing"] == pytest.approx(SPACING, rel=0.05)
    assert report["coverage"]["fraction_seen"] == pytest.approx(np.isfinite(t).mean())
    assert report["radiometry"]["source"] == "probes"
    assert (out / "preview.png").is_file() and (out / "thermal_twin.blend").is_file()
    # components from the cloud's classification; the planted anomalies at their truth centroids
    assert set(report["components"]) >= {"wall", "balcony", "door", "window_3", "ground", "roof"}
    assert np.array_equal(np.unique(np.asarray(vertex["component"])), np.arange(1, 12))
    planted = json.loads((ROOT / "sample_scenes" / "facade" / "truth.json").read_text())["anomalies"]
    wall = [a for a in report["anomalies"] if a["component"] == "wall"]
    assert len(wall) == 3
    for name, truth_anomaly in planted.items():
        nearest = min(wall, key=lambda a: np.linalg.norm(np.subtract(a["centroid"], truth_anomaly["centroid"])))
        assert np.linalg.norm(np.subtract(nearest["centroid"], truth_anomaly["centroid"])) < 0.1, name
        assert nearest["kind"] == truth_anomaly["kind"]
        assert nearest["area_m2"] == pytest.approx(truth_anomaly["area_m2"], rel=0.1), name
    assert (out / "components.csv").read_text().count("\n") >= 12
    # the saved twin: the points, framed by the review camera with the legend in view
    blender.ops.wm.open_mainfile(filepath=str(out / "thermal_twin.blend"))
    assert {"Thermal Twin View", "Thermal Legend"} <= set(blender.data.objects.keys())
    assert any(o.get("thermal_point_twin") for o in blender.data.objects)
    assert len(blender.context.scene.thermal.anomalies) == len(report["anomalies"])
    assert sum(1 for o in blender.data.objects if o.get("thermal_anomaly")) == len(report["anomalies"])
    # in Blender: points in false colour, the fields as point attributes
    blender.ops.wm.read_homefile(use_empty=True)  # the in-process bake worked in this session
    assert blender.ops.thermal.import_point_twin(filepath=str(out / "points.ply")) == {"FINISHED"}
    (obj,) = [o for o in blender.data.objects if o.get("thermal_point_twin")]
    got = np.empty(len(obj.data.vertices), np.float32)
    obj.data.attributes["temperature_c"].data.foreach_get("value", got)
    assert np.array_equal(got, np.asarray(vertex["temperature_c"]), equal_nan=True)
    material = obj.modifiers["Points"].node_group.nodes["Set Material"].inputs["Material"].default_value
    assert tuple(material["thermal_range"]) == pytest.approx(tuple(report["value_range_2_98"]))
    with pytest.raises(RuntimeError, match="not a point twin folder"):
        blender.ops.thermal.import_point_twin(filepath=str(facade_cloud / "cloud.ply"))
    cli = _profile_above_the_balcony(out, facade_cloud)
    # Blender's Point Profile on the point twin: the same entries as the command line's
    blender.context.view_layer.objects.active = obj
    assert blender.ops.thermal.point_profile(location=(6.0, 0.0, 3.5)) == {"FINISHED"}
    shown = json.loads(blender.context.scene.thermal["profile_json"])
    assert [(e["view"], e["reason"], e["value"]) for e in shown] == [
        (e["view"], e["reason"], e["value"]) for e in cli["entries"]]
    assert "Thermal Point Profile" in blender.data.images


def _profile_above_the_balcony(out, facade_cloud):
    """thermal profile on the point twin: a wall point just above the balcony. The views the
    facade's ray-cast truth says the balcony hides it from are the ones called occluded, and the
    used views read the truth (raw counts: 0.01 C per count, -100 C at 0)."""
    from sample_scenes import kit
    from sample_scenes.facade import generate as facade

    report = _profile_json([str(out), "--at", "6,0,3.5", "--radius", "0.05"])
    point = np.array(report["point"])
    truth = facade.temperature(point[None], np.array(["wall"]))[0]
    assert report["median"] * facade.SLOPE + facade.INTERCEPT == pytest.approx(truth, abs=0.05)
    assert report["around"]["points"] > 10 and report["around"]["mean"] == pytest.approx(truth, abs=0.3)
    renderer = kit.Renderer(facade.charts(), facade.temperature, facade.SKY_C)
    from thermal_twin.thermal_addon.bake.pairing import pair_views
    from thermal_twin.thermal_addon.io.colmap import read_model
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(facade_cloud / "survey.toml")
    centres = {v.name: v.thermal_from_world.centre for v in pair_views(survey, read_model(survey.colmap))[0]}
    lifted = point + np.array([0.0, -1e-3, 0.0])  # just in front of the wall, towards the cameras
    occluded = {e["view"] for e in report["entries"] if e["reason"] == "occluded"}
    used = {e["view"] for e in report["entries"] if not e["reason"]}
    assert len(occluded) >= 5 and len(used) >= 10
    # no view reads the point through the balcony; the views called occluded are hidden by the
    # truth too, but for rays that graze the balcony's edge within the cloud's spacing
    assert all(renderer.visible(lifted[None], centres[name])[0] for name in used)
    hidden = [not renderer.visible(lifted[None], centres[name])[0] for name in occluded]
    assert np.mean(hidden) >= 0.6, dict(zip(sorted(occluded), hidden))
    return report


def _profile_json(args):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["profile", *args, "--json"]) == 0
    return json.loads(buf.getvalue())


@pytest.mark.blender
def test_profile_of_a_mesh_twin_reads_the_truth(tmp_path):
    """The tiny cube (analytic temperatures, exact pinhole views): at a point on its front face,
    every view that sees it reads the truth there."""
    from sample_scenes.tiny import generate as tiny

    out = tmp_path / "twin"
    assert _bake(ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml", out, "--resolution", "64",
                 "--engine", "projection") == 0
    report = _profile_json([str(out), "--at", "0.1,-0.6,0.5"])
    point = np.array(report["point"])
    assert point == pytest.approx([0.1, -0.5, 0.5], abs=1e-9)  # the closest point of the front face
    truth = tiny.temperature(point[None], np.array(["cube"]))[0]
    used = [e["value"] for e in report["entries"] if not e["reason"]]
    assert len(used) >= 2 and np.allclose(used, truth, atol=0.02)
    assert {e["reason"] for e in report["entries"]} - {""} <= {
        "sees the back of the surface", "outside the image", "occluded", "behind the camera",
        "on a depth or component edge, or the image border"}


@pytest.mark.blender
def test_the_balcony_hides_the_wall_behind_it(facade_cloud):
    """Per view, the wall points that the facade's ray-cast truth finds hidden behind the balcony
    get no sample from that view (the splat buffer must cover the wall's pixels there)."""
    from sample_scenes import kit
    from sample_scenes.facade import generate as facade
    from thermal_twin.thermal_addon.app.point_bake import bake_points
    from thermal_twin.thermal_addon.bake.pairing import pair_views
    from thermal_twin.thermal_addon.io.colmap import read_model
    from thermal_twin.thermal_addon.io.point_clouds import read_cloud
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(facade_cloud / "survey.toml")
    cloud = read_cloud(facade_cloud / "cloud.ply")
    truth = np.load(facade_cloud / "truth.npz")
    views = pair_views(survey, read_model(survey.colmap))[0]
    x0, x1, z0, z1, _ = facade.BALCONY
    xyz = cloud.xyz
    behind = (truth["component"] == "wall") & (xyz[:, 0] > x0 - 1) & (xyz[:, 0] < x1 + 1) & (xyz[:, 2] < z1 + 1.5)
    renderer = kit.Renderer(facade.charts(), facade.temperature, facade.SKY_C)
    sampled = {}
    bake_points(survey, cloud, views, on_view=lambda view, seen, idx, value, weight, cos: sampled.__setitem__(
        view.name, idx[weight > 0]))
    checked = 0
    for view in views:
        rows = np.flatnonzero(behind)
        hidden = rows[~renderer.visible(xyz[rows], view.thermal_from_world.centre)]
        if hidden.size < 200:
            continue
        checked += 1
        wrong = np.intersect1d(hidden, sampled[view.name])
        assert wrong.size <= 0.005 * hidden.size, (view.name, wrong.size, hidden.size)
    assert checked >= 5  # the survey has views looking up and down past the balcony


def _ply(path, names_types, rows):
    from plyfile import PlyData, PlyElement

    data = np.array(rows, dtype=names_types)
    PlyData([PlyElement.describe(data, "vertex" if names_types[0][0] == "x" else "face_thing")]).write(str(path))


@pytest.mark.blender
def test_bad_clouds_are_named(tmp_path, capsys):
    import laspy

    facade = ROOT / "sample_scenes" / "facade"
    cases = {}
    _ply(tmp_path / "empty.ply", [("x", "f4"), ("y", "f4"), ("z", "f4")], [])
    cases["empty.ply"] = "no points"
    _ply(tmp_path / "nan.ply", [("x", "f4"), ("y", "f4"), ("z", "f4")], [(0, 0, 0), (np.nan, 1, 2)])
    cases["nan.ply"] = "NaN or infinite"
    _ply(tmp_path / "novertex.ply", [("a", "f4")], [(1.0,)])
    cases["novertex.ply"] = "no vertex element"
    (tmp_path / "garbage.las").write_bytes(b"LASF" + b"\x00" * 50)
    cases["garbage.las"] = "not a readable LAS/LAZ"
    las = laspy.LasData(laspy.LasHeader(point_format=3, version="1.2"))
    las.x, las.y, las.z = np.zeros(3), np.ones(3), np.arange(3.0)
    las.write(str(tmp_path / "odd.las"))
    raw = bytearray((tmp_path / "odd.las").read_bytes())
    raw[104] = 42  # point data format id: no such format
    (tmp_path / "odd.las").write_bytes(bytes(raw))
    cases["odd.las"] = "not a readable LAS/LAZ"
    for name, message in cases.items():
        survey = tmp_path / f"{name}.toml"
        survey.write_text(f'''[reconstruction]
colmap = "{facade / "colmap" / "sparse" / "0"}"
points = "{tmp_path / name}"
[thermal]
images = "{facade / "thermal"}"
pairing = "stem"
stem_replace = ["_W", "_T"]
format = "png"
[thermal.camera]
model = "PINHOLE"
width = 640
height = 512
params = [500.0, 500.0, 320.0, 256.0]
''')
        assert _bake(survey, tmp_path / f"out_{name}") == 2, name
        err = capsys.readouterr().err
        assert name in err and message in err, (name, err)
        assert "Traceback" not in err
        assert not (tmp_path / f"out_{name}" / "report.json").exists()


@pytest.mark.blender
def test_las_in_las_out_keeps_the_input_fields(facade_cloud, tmp_path):
    """A LAS cloud (intensity and classes, a few views): points.las is the input with the thermal
    fields as extra bytes, the same numbers as points.ply."""
    import laspy
    from plyfile import PlyData

    from sample_scenes.facade_points.generate import CLASSES, survey_text
    from thermal_twin.thermal_addon.io.point_clouds import read_cloud

    cloud = read_cloud(facade_cloud / "cloud.ply")
    keep = np.arange(0, len(cloud), 7)
    las = laspy.LasData(laspy.LasHeader(point_format=6, version="1.4"))  # 8-bit classes (user codes >= 64)
    las.header.offsets, las.header.scales = [0, 0, 0], [0.0001, 0.0001, 0.0001]
    las.x, las.y, las.z = cloud.xyz[keep].T
    las.intensity = (keep % 1000).astype(np.uint16)
    comps = np.load(facade_cloud / "truth.npz")["component"][keep]
    las.classification = np.array([CLASSES[c] for c in comps], np.uint8)  # the classes the survey names
    las.write(str(tmp_path / "cloud.las"))
    (tmp_path / "survey.toml").write_text(survey_text(str(ROOT / "sample_scenes" / "facade"),
                                                      str(tmp_path / "cloud.las")))
    out = tmp_path / "twin"
    assert _bake(tmp_path / "survey.toml", out, "--views", "10:20") == 0
    got = laspy.read(str(out / "points.las"))
    assert {"temperature_c", "views", "std_c", "raw"} <= set(got.point_format.extra_dimension_names)
    assert np.array_equal(got.intensity, las.intensity) and np.array_equal(got.classification, las.classification)
    assert np.allclose(got.x, las.x, atol=1e-4) and len(got.points) == len(keep)
    ply = PlyData.read(str(out / "points.ply"))["vertex"].data
    assert np.array_equal(np.asarray(got["temperature_c"]), np.asarray(ply["temperature_c"]), equal_nan=True)
    assert np.array_equal(np.asarray(got["views"]), np.asarray(ply["views"]))
    assert "intensity" in ply.dtype.names  # the PLY carries the input's own fields too
    assert int(np.asarray(got["views"]).max()) <= 10


@pytest.mark.blender
def test_real_sparse_points_are_seen_by_the_images_that_observed_them():
    """The real DJI survey's 10,075 COLMAP points as a point twin (no cloud given): COLMAP's own
    tracks say which images observed each point; the splat visibility must agree."""
    import pycolmap
    from conftest import dataset

    from thermal_twin.thermal_addon.app.point_bake import bake_points, load_points
    from thermal_twin.thermal_addon.bake.pairing import pair_views
    from thermal_twin.thermal_addon.io.colmap import read_model
    from thermal_twin.thermal_addon.survey.schema import load_survey

    root = dataset("dji_m2ea_nadir")
    text = f"""[reconstruction]
colmap = "{root / 'colmap_sparse'}"
[thermal]
images = "{root / 'images'}"
pairing = "colmap"
format = "dji_rjpeg"
values = "raw"
[bake]
target = "points"
max_incidence_deg = 70
"""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        survey_file = Path(tmp) / "survey.toml"
        survey_file.write_text(text)
        survey = load_survey(survey_file)
        cloud = load_points(survey)
        model = read_model(survey.colmap)
        views = pair_views(survey, model)[0]
        got = {}
        result = bake_points(survey, cloud, views, on_view=lambda view, seen, idx, value, weight, cos: got.__setitem__(
            view.colmap_image_id, (set(np.flatnonzero(seen)), set(idx[weight > 0]))))
    index = {int(pid): k for k, pid in enumerate(cloud.attributes["colmap_point_id"])}
    observations = reached = sampled = 0
    for pid, point in pycolmap.Reconstruction(str(survey.colmap)).points3D.items():
        for element in point.track.elements:
            seen, used = got[element.image_id]
            observations += 1
            reached += index[pid] in seen
            sampled += index[pid] in used
    assert observations > 45000
    # measured 0.981 (0.985 with discs to the 6th neighbour on planes fitted to all 12 neighbours,
    # 0.990 with the oriented discs' depth buffer, 0.982 before it)
    assert reached / observations > 0.97
    assert sampled / observations > 0.94  # 0.962: the rest sit on edge-weighted or grazing pixels
    fused = result.fusion.result("mean")
    assert np.isfinite(fused.value).mean() > 0.99


def test_components_from_boxes_and_classes(tmp_path):
    """Boxes: the first that holds a point names it; classes: ASPRS names unless the survey names
    the code; a [components.NAME] that names nothing is an error, as on a mesh."""
    from types import SimpleNamespace

    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.io.point_clouds import PointCloud
    from thermal_twin.thermal_addon.points.components import point_components

    xyz = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [5.0, 5.0, 5.0], [0.9, 0.5, 0.5]])
    cloud = PointCloud(tmp_path / "c.ply", xyz, None, {"classification": np.array([6, 2, 6, 70], np.uint8)})
    boxes = tmp_path / "boxes.csv"
    boxes.write_text("name,xmin,ymin,zmin,xmax,ymax,zmax\nleft,0,0,0,1,1,1\nright,0.8,0,0,2,1,1\n")

    def survey(source, settings=None, path=boxes):
        return SimpleNamespace(component_source=source, component_boxes=path, component_settings=settings or {},
                               component_defaults={}, path=tmp_path / "survey.toml")

    ids, comps = point_components(cloud, survey("boxes"))
    assert [c.name for c in comps] == ["left", "right"] and ids.tolist() == [1, 2, 0, 1]
    ids, comps = point_components(cloud, survey("classification", {"plant_room": {"class": 70}}))
    assert [c.name for c in comps] == ["ground", "building", "plant_room"] and ids.tolist() == [2, 1, 2, 3]
    with pytest.raises(InputError, match=r"\[components.roof\] names no component"):
        point_components(cloud, survey("classification", {"roof": {"warm_delta_c": 2.0}}))
    boxes.write_text("name,xmin,ymin,zmin,xmax,ymax,zmax\nbad,0,0,0,-1,1,1\n")
    with pytest.raises(InputError, match="line 2"):
        point_components(cloud, survey("boxes"))
    with pytest.raises(InputError, match="no classification field"):
        point_components(PointCloud(tmp_path / "c.ply", xyz), survey("classification"))


@pytest.mark.slow  # four bakes of the cloud; make test keeps tests/test_resume.py's shards of a mesh twin (the same
@pytest.mark.blender  # view cache and fuse command) and tests/test_hostile.py's fuse of shards
def test_point_shards_fuse_into_the_same_floats_as_one_run(facade_cloud, facade_twin, tmp_path):
    from plyfile import PlyData

    survey = facade_cloud / "survey.toml"
    assert _bake(survey, tmp_path / "a", "--views", "0:12", "--cache-only") == 0
    assert _bake(survey, tmp_path / "b", "--views", "12:30", "--cache-only") == 0
    assert not (tmp_path / "a" / "points.ply").exists()  # a shard writes its cache only
    assert main(["fuse", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "c"),
                 "--survey", str(survey)]) == 2  # views 30:42 are in neither shard: named, not baked
    assert _bake(survey, tmp_path / "d", "--views", "30:42", "--cache-only") == 0
    assert main(["fuse", str(tmp_path / "a"), str(tmp_path / "b"), str(tmp_path / "d"), "--out",
                 str(tmp_path / "c")]) == 0
    fused = PlyData.read(str(tmp_path / "c" / "points.ply"))["vertex"].data
    whole = PlyData.read(str(facade_twin / "points.ply"))["vertex"].data  # the same survey in one run
    for field in ("temperature_c", "raw", "views", "std_c", "component"):
        assert np.array_equal(np.asarray(fused[field]), np.asarray(whole[field]), equal_nan=True), field
    report = json.loads((tmp_path / "c" / "report.json").read_text())
    assert report["cache"]["views_from_cache"] == 42 and report["cache"]["views_baked"] == 0


def test_neighbours_are_exact_and_repeat():
    """FLANN's single k-d tree with unlimited checks against brute force (distances), twice alike."""
    from thermal_twin.thermal_addon.points.twin import neighbours

    rng = np.random.default_rng(5)
    points = rng.normal(size=(2000, 3)) * [5.0, 1.0, 0.2] + [3e2, -4e2, 10.0]
    dist, idx = neighbours(points, 12)
    brute = np.sort(np.linalg.norm(points[:, None] - points[None], axis=2), axis=1)[:, 1:13]
    assert np.allclose(dist, brute, rtol=1e-5, atol=1e-6)  # float32 search coordinates
    assert np.array_equal(idx, neighbours(points, 12)[1])



@pytest.mark.parametrize("seed", [0, 1])
def test_the_occluders_planes_follow_a_strip_narrower_than_the_neighbourhood(seed):
    """A slab 2 x 2 x 0.2 m sampled at random (6,000 points, 4.7 cm apart): a side point's 12
    neighbours reach the top and the bottom, and the plane fitted to all of them tilts across the
    side (75 % of the side points within 10 degrees of their face, 96 % of the top's and bottom's);
    the plane most of them lie on (point_twin.robust_planes) follows it: measured 98.2 % and
    97.6 % (seeds 0 and 1), 99.7 %. Truth: the box's face normals."""
    import trimesh

    from thermal_twin.thermal_addon.points import twin

    box = trimesh.creation.box(extents=(2.0, 2.0, 0.2))
    xyz, face = trimesh.sample.sample_surface(box, 6000, seed=seed)
    xyz, true_n = np.asarray(xyz, np.float64), box.face_normals[face]
    dist, idx = twin.neighbours(xyz, twin.NEIGHBOURS)
    planes, noise, surfels = twin.occluders(xyz, idx, twin.plane_normals(xyz, idx), twin.splat_spacing(dist))
    assert noise < 1e-9  # a clean cloud: its noise about its planes is none
    good = surfels.planar & (np.abs(np.einsum("ij,ij->i", planes, true_n)) > np.cos(np.radians(10)))
    side = np.abs(true_n[:, 2]) < 0.5
    assert good[side].mean() > 0.95 and good[~side].mean() > 0.99, (good[side].mean(), good[~side].mean())

@pytest.mark.blender
def test_an_e57_with_two_posed_scans_is_one_cloud(tmp_path, capsys):
    """Two scans of one E57, each with its own pose (pye57 writes them, a quaternion and a
    translation), come back as one cloud in the file's frame with their intensity; a damaged
    E57 is named."""
    import pye57

    from thermal_twin.thermal_addon.io.point_clouds import read_cloud

    rng = np.random.default_rng(2)
    local = [rng.uniform(-1, 1, (500, 3)), rng.uniform(-1, 1, (300, 3))]
    angle = np.radians(30.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    shift = np.array([10.0, -4.0, 2.0])
    e57 = pye57.E57(str(tmp_path / "scans.e57"), mode="w")
    e57.write_scan_raw({"cartesianX": local[0][:, 0], "cartesianY": local[0][:, 1], "cartesianZ": local[0][:, 2],
                        "intensity": np.full(500, 0.25)})
    e57.write_scan_raw({"cartesianX": local[1][:, 0], "cartesianY": local[1][:, 1], "cartesianZ": local[1][:, 2],
                        "intensity": np.full(300, 0.75)},
                       rotation=[np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)], translation=shift)
    e57.close()
    cloud = read_cloud(tmp_path / "scans.e57")
    assert len(cloud) == 800 and np.allclose(cloud.xyz[:500], local[0])
    assert np.allclose(cloud.xyz[500:], local[1] @ rotation.T + shift, atol=1e-9)
    assert np.array_equal(cloud.attributes["scan"], np.repeat([0, 1], [500, 300]))
    assert np.allclose(cloud.attributes["intensity"], np.repeat([0.25, 0.75], [500, 300]))
    (tmp_path / "bad.e57").write_bytes(b"ASTM-E57" + b"\0" * 100)
    with pytest.raises(Exception, match="not a readable E57"):
        read_cloud(tmp_path / "bad.e57")


def _labels_match(facade_cloud, source, **extra):
    from types import SimpleNamespace

    from thermal_twin.thermal_addon.io.point_clouds import read_cloud
    from thermal_twin.thermal_addon.points.components import point_components

    cloud = read_cloud(facade_cloud / "cloud.ply")
    truth = np.load(facade_cloud / "truth.npz")
    survey = SimpleNamespace(**{"component_source": source, "component_settings": {}, "component_defaults": {},
                                "path": facade_cloud / "survey.toml", "mesh": None, "ifc": None, **extra})
    ids, components = point_components(cloud, survey)
    names = np.array(["untagged"] + [c.name for c in components])[ids]
    interior = truth["interior"]
    return np.mean(names[interior] == truth["component"][interior]), components


@pytest.mark.blender
def test_components_from_the_nearest_mesh_material_or_ifc_element(facade_cloud, tmp_path, blender):
    """The facade cloud tagged by the facade mesh's materials, and by an IFC of it (one element per
    group), against the truth component of every interior point."""
    import sys

    sys.path.insert(0, str(ROOT / "tests"))
    from test_components_blender import _facade_ifc

    agree, _ = _labels_match(facade_cloud, "materials", mesh=ROOT / "sample_scenes" / "facade" / "mesh.obj")
    assert agree > 0.999
    guids = _facade_ifc(tmp_path / "facade.ifc", blender)
    agree, components = _labels_match(facade_cloud, "ifc", ifc=tmp_path / "facade.ifc")
    assert agree > 0.999
    by_name = {c.name: c for c in components}
    assert by_name["wall"].ifc_guid == guids["wall"] and by_name["wall"].ifc_class == "IfcWall"
    assert by_name["wall"].type == "wall"



@pytest.mark.blender
def test_bake_point_twin_in_blender_leaves_the_scene_and_adds_the_twin(blender, tmp_path):
    """The Bake panel's Bake Point Twin: the tiny survey's COLMAP points, baked into a folder; the
    user's objects stay, the point twin joins them, and no .blend replaces the open file."""
    from point_surveys import tiny_point_survey

    tiny = ROOT / "sample_scenes" / "tiny" / "pinhole"
    survey = tmp_path / "survey.toml"
    survey.write_text(tiny_point_survey(tiny))
    blender.ops.mesh.primitive_cube_add()
    mine = sorted(o.name for o in blender.data.objects)
    blender.context.scene.thermal.survey_path = str(survey)
    assert blender.ops.thermal.bake_point_twin(out=str(tmp_path / "twin")) == {"FINISHED"}
    twins = [o for o in blender.data.objects if o.get("thermal_point_twin")]
    assert len(twins) == 1 and set(mine) <= {o.name for o in blender.data.objects}
    report = json.loads((tmp_path / "twin" / "report.json").read_text())
    assert report["files"]["thermal_twin.blend"].startswith("skipped") and report["coverage"]["fraction_seen"] > 0.8
    assert not (tmp_path / "twin" / "thermal_twin.blend").exists()
    blender.context.scene.thermal.survey_path = str(tiny / "survey.toml")  # a mesh survey: said so
    with pytest.raises(RuntimeError, match="bakes a mesh"):
        blender.ops.thermal.bake_point_twin(out=str(tmp_path / "twin2"))
