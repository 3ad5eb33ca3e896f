"""Georeferencing: the facade moved by a known similarity into UTM (large coordinates), GCPs given by
their pixels in the COLMAP images with 1 px noise, triangulated, fitted, checked."""

import contextlib
import io
import json

import numpy as np
import pytest
from conftest import ROOT, tiny_survey_copy

from thermal_twin.thermal_addon.app.cli import main
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.geo.georeference import Similarity, fit, umeyama

FACADE = ROOT / "sample_scenes" / "facade"


def _rotation(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


TRUTH = Similarity(1.37, _rotation([0.1, -0.05, 1.0], 37.0), np.array([512345.678, 5401234.567, 312.5]))
# markers on the facade and on the ground in front of it (a survey's usual spread: not all in one plane)
GCPS = {"wall_sw": (0.3, 0.0, 0.3), "wall_se": (11.7, 0.0, 0.3), "wall_nw": (0.3, 0.0, 6.7),
        "wall_ne": (11.7, 0.0, 6.7), "balcony": (4.1, -1.2, 3.1), "door": (6.0, 0.03, 1.1),
        "ground_w": (1.0, -1.5, 0.0), "ground_e": (11.0, -1.5, 0.0),
        "check_1": (9.0, 0.0, 5.5), "check_2": (6.0, -2.0, 0.0)}


def _gcp_csv(path, noise_px=1.0, blunder=None, seed=7):
    from thermal_twin.thermal_addon.io.colmap import read_model

    model = read_model(FACADE / "colmap" / "sparse" / "0")
    rng = np.random.default_rng(seed)
    rows = ["name,easting,northing,height,image,px,py,role"]
    for name, local in GCPS.items():
        world = TRUTH.apply(np.array(local)[None])[0]
        if name == blunder:
            world = world + [0.0, 0.5, 0.0]
        seen = 0
        for image in sorted(model.images.values(), key=lambda im: im.name):
            cam = model.cameras[image.camera_id]
            x = image.cam_from_world.apply(np.array(local)[None])
            xy = cam.img_from_cam(x)[0]
            if x[0, 2] <= 0 or not np.all(np.isfinite(xy)) or not (50 < xy[0] < cam.width - 50 and
                                                                   50 < xy[1] < cam.height - 50):
                continue
            xy = xy + rng.normal(0, noise_px, 2)
            role = "check" if name.startswith("check") else "control"
            rows.append(f"{name},{world[0]:.4f},{world[1]:.4f},{world[2]:.4f},{image.name},{xy[0]:.3f},{xy[1]:.3f},"
                        f"{role}")
            seen += 1
        assert seen >= 3, name
    path.write_text("\n".join(rows) + "\n")


def _survey(tmp_path, **geo):
    text = (FACADE / "survey.toml").read_text()
    for key in ("colmap/sparse/0", "mesh.obj", "thermal", "probes.csv"):
        text = text.replace(f'"{key}"', f'"{FACADE / key}"')
    extra = "\n[georeference]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in geo.items())
    path = tmp_path / "survey.toml"
    path.write_text(text + extra)
    return path


def _georeference(survey):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["georeference", str(survey), "--json"])
    return code, (json.loads(buf.getvalue()) if code == 0 else None)


def test_gcps_by_pixels_recover_the_similarity(tmp_path):
    _gcp_csv(tmp_path / "gcps.csv")
    code, r = _georeference(_survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv")))
    assert code == 0 and r["crs"] == "EPSG:32633" and "UTM zone 33N" in r["crs_name"]
    got = Similarity(r["scale"], np.array(r["rotation"]), np.array(r["translation"]))
    assert got.angle_to(TRUTH) < 0.01  # degrees
    corners = np.array([[x, y, z] for x in (0, 12) for y in (-1.2, 0) for z in (0, 7)], float)
    assert np.max(np.linalg.norm(got.apply(corners) - TRUTH.apply(corners), axis=1)) < 0.01  # metres
    assert set(r["residuals"]) == {"wall_sw", "wall_se", "wall_nw", "wall_ne", "balcony", "door", "ground_w",
                                   "ground_e"}
    assert set(r["check_errors"]) == {"check_1", "check_2"}
    assert all(e["error_m"] < 0.02 for e in r["check_errors"].values())
    assert r["outliers"] == [] and r["rms_m"] < 0.01
    # the local offset: whole kilometres below the coordinates, so float32 keeps millimetres
    offset = np.array(r["local_offset"])
    assert np.all(offset % 1000 == 0) and np.all(np.abs(TRUTH.apply(corners) - offset) < 2000)
    shifted = (TRUTH.apply(corners) - offset).astype(np.float32).astype(np.float64) + offset
    assert np.max(np.abs(shifted - TRUTH.apply(corners))) < 1e-3


def test_a_blunder_is_named_and_left_out(tmp_path):
    _gcp_csv(tmp_path / "gcps.csv", blunder="door")
    code, r = _georeference(_survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv")))
    assert code == 0 and [o["name"] for o in r["outliers"]] == ["door"]
    assert r["outliers"][0]["error_m"] == pytest.approx(0.5, abs=0.05)
    got = Similarity(r["scale"], np.array(r["rotation"]), np.array(r["translation"]))
    assert got.angle_to(TRUTH) < 0.01


def test_umeyama_is_exact_and_bad_inputs_are_named(tmp_path, capsys):
    rng = np.random.default_rng(1)
    src = rng.normal(size=(10, 3))
    got = umeyama(src, TRUTH.apply(src))
    # exact up to float64 at 5e6 m coordinates (1e-9 m) over points a metre apart
    assert got.scale == pytest.approx(TRUTH.scale, rel=1e-8) and got.angle_to(TRUTH) < 1e-6
    assert np.allclose(got.translation, TRUTH.translation, atol=1e-6)
    with pytest.raises(InputError, match="collinear"):
        line = np.outer(np.arange(5.0), [1, 2, 3])
        fit([(f"p{k}", p, p, "control") for k, p in enumerate(line)], ["gcps"])
    with pytest.raises(InputError, match="at least 3"):
        fit([("a", src[0], src[0], "control"), ("b", src[1], src[1], "check")], ["gcps"])
    (tmp_path / "gcps.csv").write_text("name,easting,northing\na,1,2\n")
    assert _georeference(_survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv")))[0] == 2
    assert "gcps.csv" in capsys.readouterr().err
    _gcp_csv(tmp_path / "gcps.csv")
    assert _georeference(_survey(tmp_path, crs="EPSG:999999", gcps=str(tmp_path / "gcps.csv")))[0] == 2
    assert "not a CRS" in capsys.readouterr().err
    text = (tmp_path / "gcps.csv").read_text().splitlines()
    name, *rest = text[1].split(",")
    rest[-3] = "9999.0"  # px far outside the image
    (tmp_path / "gcps.csv").write_text("\n".join([text[0], ",".join([name, *rest])] + text[2:]) + "\n")
    assert _georeference(_survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv")))[0] == 2
    err = capsys.readouterr().err
    assert f"GCP {name!r}" in err and "outside" in err and "gcps.csv" in err
    fixed = TRUTH.matrix().tolist()
    code, r = _georeference(_survey(tmp_path, crs="EPSG:32633", transform=fixed))
    assert code == 0 and r["scale"] == pytest.approx(TRUTH.scale) and r["sources"] == ["transform"]


@pytest.mark.blender
def test_a_georeferenced_bake_delivers_in_the_crs(blender, tmp_path):
    """The tiny survey moved by TRUTH (coordinates of 5e6 m): report.json says the CRS and the map;
    the GLB, the IFC and the saved .blend hold the twin in the CRS less the local offset (stated in
    each), and nothing in the .blend is more than 1 mm from the float64 truth."""
    import bpy
    import ifcopenshell

    fixed = TRUTH.matrix().tolist()
    survey = tiny_survey_copy(tmp_path, f'\n[georeference]\ncrs = "EPSG:25832"\ntransform = {fixed}\n')
    out = tmp_path / "twin"
    assert main(["bake", str(survey), "--out", str(out), "--resolution", "32",
                 "--engine", "projection"]) == 0
    geo = json.loads((out / "report.json").read_text())["georeference"]
    assert geo["crs"] == "EPSG:25832" and np.allclose(geo["matrix"], fixed)
    offset = np.array(geo["local_offset"])
    assert np.all(offset % 1000 == 0) and list(offset) == [512000.0, 5401000.0, 0.0]
    # areas are square metres of the CRS (the fit's scale), centroids stay in the reconstruction frame
    (tmp_path / "plain_survey").mkdir()
    plain_survey = tiny_survey_copy(tmp_path / "plain_survey")
    assert main(["bake", str(plain_survey), "--out", str(tmp_path / "plain"), "--resolution", "32",
                 "--engine", "projection"]) == 0
    plain = json.loads((tmp_path / "plain" / "report.json").read_text())
    metric = json.loads((out / "report.json").read_text())
    for name, comp in plain["components"].items():
        assert metric["components"][name]["area_m2"] == pytest.approx(comp["area_m2"] * TRUTH.scale ** 2, rel=1e-6)
    assert len(plain["anomalies"]) == len(metric["anomalies"]) > 0
    for a, b in zip(plain["anomalies"], metric["anomalies"]):
        assert b["area_m2"] == pytest.approx(a["area_m2"] * TRUTH.scale ** 2, rel=1e-6)
        assert np.allclose(a["centroid"], b["centroid"], atol=1e-9)
        # and each centroid in the CRS too, where the test's own similarity puts it
        assert np.allclose(b["centroid_crs"], TRUTH.apply(np.array(b["centroid"])[None])[0], atol=1e-6)
        assert "centroid_crs" not in a
    assert "EPSG:25832" in metric["coordinates"]["centroid_crs"]
    assert "reconstruction units" in plain["coordinates"]["centroid"]
    assert "reconstruction units" in (tmp_path / "plain" / "report.html").read_text()
    assert "(E, N, H) EPSG:25832" in (out / "report.html").read_text()
    # the cube's top corner (reconstruction frame) and where it is on Earth
    local = np.array([[0.5, 0.5, 1.0], [-2.0, -2.0, 0.0]])
    truth = TRUTH.apply(local)
    # the .blend: placed, every vertex of the twin within 1 mm of the float64 truth
    bpy.ops.wm.open_mainfile(filepath=str(out / "thermal_twin.blend"))
    scene = bpy.context.scene
    assert scene.thermal.georeference_crs == "EPSG:25832" and list(scene.thermal.georeference_offset) == list(offset)
    twin = next(o for o in scene.objects if o.type == "MESH" and o.data.uv_layers and o.parent is not None)
    assert twin.parent.name.startswith("Georeference")
    world = np.array(twin.matrix_world)
    co = np.array([v.co for v in twin.data.vertices], np.float64)
    blender_world = co @ world[:3, :3].T + world[:3, 3]  # float32 matrices, as Blender holds them
    recon = co @ np.array(twin.matrix_basis)[:3, :3].T + np.array(twin.matrix_basis)[:3, 3]
    assert np.max(np.abs(blender_world + offset - TRUTH.apply(recon))) < 1e-3
    assert np.max(np.abs(blender_world)) < 2000  # what float32 holds to a tenth of a millimetre
    # back to the reconstruction frame: every object exactly where it was
    from thermal_twin.thermal_addon.scene import georeference as scene_geo

    before = {o.name: np.array(o.matrix_basis) for o in scene_geo.root(scene).children}
    clip = {o.name: o.data.clip_end / o.data[scene_geo.CLIP_KEY] for o in scene.objects if o.type == "CAMERA"}
    scene_geo.back_to_reconstruction(scene)
    assert not scene_geo.placed(scene)
    assert len(before) > 3 and all(np.array_equal(np.array(scene.objects[n].matrix_world), m)
                                   for n, m in before.items())
    assert clip and all(scene.objects[n].data.clip_end == pytest.approx(c) for n, c in clip.items())
    # the GLB: the node's extras name the CRS and offset; glTF is Y up (x = E, y = H, z = -N)
    import struct

    import trimesh

    data = (out / "twin.glb").read_bytes()
    (node,) = json.loads(data[20:20 + struct.unpack("<I", data[12:16])[0]])["nodes"]  # the GLB's JSON chunk
    assert node["extras"] == {"thermal_crs": "EPSG:25832", "thermal_local_offset": list(offset)}
    glb = trimesh.load(str(out / "twin.glb"), process=False)
    vertices = glb.to_geometry().vertices
    enu = np.column_stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]]) + offset
    for p in truth:
        assert np.min(np.linalg.norm(enu - p, axis=1)) < 1e-3
    # the IFC: geometry less the offset, and the map conversion that adds it back
    model = ifcopenshell.open(str(out / "inspection.ifc"))
    conversion = model.by_type("IfcMapConversion")[0]
    assert (conversion.Eastings, conversion.Northings, conversion.OrthogonalHeight) == tuple(offset)
    assert conversion.TargetCRS.Name == "EPSG:25832"
    # read back by IfcOpenShell's own geolocation: the twin's vertices land where it is, within 1 cm
    import ifcopenshell.geom
    import ifcopenshell.util.geolocation as geolocation

    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    settings.set("convert-back-units", True)
    placed = np.vstack([np.asarray(ifcopenshell.geom.create_shape(settings, e).geometry.verts, float).reshape(-1, 3)
                        for e in model.by_type("IfcBuildingElementProxy") if e.Representation])
    enh = np.array([geolocation.auto_xyz2enh(model, *v) for v in placed])
    for p in truth:
        assert np.min(np.linalg.norm(enh - p, axis=1)) < 0.01
    # thermal profile at the cube's top corner given in the CRS: found, and said in both frames
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["profile", str(out), "--at", ",".join(f"{v:.4f}" for v in truth[0]), "--crs", "--json"]) == 0
    r = json.loads(buf.getvalue())
    assert np.allclose(r["point"], local[0], atol=1e-3) and np.allclose(r["point_crs"], truth[0], atol=2e-3)
    assert r["crs"] == "EPSG:25832"


def test_a_gps_lag_along_the_flight_is_estimated():
    """A lawnmower flight whose GPS fixes lie 2.5 m ahead of the shutter (latency at a steady
    speed), with 0.3 m of noise: the along-track offset is found, and the similarity with it."""
    from thermal_twin.thermal_addon.geo.georeference import fit_along_track, flight_directions

    rng = np.random.default_rng(4)
    # four legs of 12 shots, 90 m long and 20 m apart in the CRS (the fit's precision is the GPS
    # noise over the flight's size)
    legs = [np.column_stack([np.arange(12) * 6.0 * (1 if k % 2 == 0 else -1) + (0 if k % 2 == 0 else 66.0),
                             np.full(12, 15.0 * k), np.full(12, 80.0)]) for k in range(4)]
    local = np.vstack(legs)  # reconstruction frame, capture order
    world_true = TRUTH.apply(local)
    # the drone flies each leg straight (+E, -E, ... turned into the CRS), the leg ends included
    legs_dir = np.repeat([[1.0, 0, 0], [-1.0, 0, 0]] * 2, 12, axis=0) @ TRUTH.rotation.T * [1, 1, 0]
    ahead = legs_dir / np.linalg.norm(legs_dir, axis=1, keepdims=True)
    gps = world_true + 2.5 * ahead + rng.normal(0, 0.3, world_true.shape)
    names = [f"img_{k:03d}" for k in range(len(local))]
    pairs = [(n, c, g, "control") for n, c, g in zip(names, local, gps)]
    result = fit_along_track(lambda p: fit(p, ["gps"]), pairs, names)
    s = result.summary()
    assert s["gps_along_track"]["offset_m"] == pytest.approx(2.5, abs=0.15)
    assert s["rms_m"] < 0.6 < s["gps_along_track"]["rms_without_m"]
    # the precision a fit of 48 fixes of 0.3 m noise over a 90 m x 45 m flight can have
    # (0.3 / sqrt(48) / ~35 m: ~0.05 deg and ~0.1 % of scale, one sigma)
    assert result.transform.angle_to(TRUTH) < 0.15
    assert result.transform.scale == pytest.approx(TRUTH.scale, rel=3.5e-3)
    # the cameras where they were: within 0.25 m (here 0.19 m); without the term, a metre off (here 1.02 m)
    assert np.linalg.norm(result.transform.apply(local) - world_true, axis=1).max() < 0.25
    # the cameras either side of a turn take their own leg's direction
    assert np.allclose(flight_directions(TRUTH.apply(local)), ahead, atol=1e-9)
    plain = fit(pairs, ["gps"])
    assert np.linalg.norm(plain.transform.apply(local) - world_true, axis=1).max() > 0.5


@pytest.mark.blender
def test_a_georeferenced_point_twin_writes_las_in_the_crs(blender, tmp_path):
    """The tiny survey's COLMAP points as a point twin, georeferenced by TRUTH: points.laz holds
    every point at its float64 CRS position (LAS keeps 1 mm) with the CRS in its header."""
    import laspy
    from point_surveys import tiny_point_survey

    from thermal_twin.thermal_addon.io.point_clouds import read_cloud

    tiny = ROOT / "sample_scenes" / "tiny" / "pinhole"
    survey = tmp_path / "survey.toml"
    survey.write_text(tiny_point_survey(tiny) + f'[georeference]\ncrs = "EPSG:32633"\ntransform = '
                                                f'{TRUTH.matrix().tolist()}\n')
    out = tmp_path / "points"
    assert main(["bake", str(survey), "--out", str(out)]) == 0
    local = read_cloud(out / "points.ply")  # the reconstruction frame
    las = laspy.read(str(out / "points.laz"))
    assert las.header.parse_crs().to_epsg() == 32633
    xyz = np.column_stack([las.x, las.y, las.z])
    assert np.max(np.abs(xyz - TRUTH.apply(local.xyz))) < 0.001
    assert np.allclose(np.asarray(las["temperature_c"]), local.attributes["temperature_c"], equal_nan=True)
    report = json.loads((out / "report.json").read_text())
    assert "points.laz" in report["files"] and "EPSG:32633" in report["files"]["points.laz"]


def test_images_without_gps_are_named_and_the_rest_fit(tmp_path, monkeypatch):
    """The real flight with two images' GPS taken away: fitted from the other 31, the two named."""
    from conftest import dataset

    from thermal_twin.thermal_addon.io import pose_hints

    real = pose_hints.read_pose_hints
    files = sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))
    gone = {files[3].name, files[20].name}

    def hints(path):
        h = real(path)
        if path.name in gone:
            h.latitude_deg = h.longitude_deg = None
        return h

    monkeypatch.setattr(pose_hints, "read_pose_hints", hints)
    survey = tmp_path / "survey.toml"
    survey.write_text(f"""[reconstruction]
colmap = "{dataset("dji_m2ea_nadir", "colmap_sparse")}"
[thermal]
images = "{dataset("dji_m2ea_nadir", "images")}"
pairing = "colmap"
format = "dji_rjpeg"
[georeference]
crs = "auto-utm"
gps = "exif"
""")
    code, r = _georeference(survey)
    assert code == 0 and len(r["residuals"]) == 31 and r["rms_m"] < 1.5
    (warning,) = r["warnings"]
    assert "2 image(s)" in warning and all(name in warning for name in gone)
