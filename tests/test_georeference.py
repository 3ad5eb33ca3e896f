"""Georeferencing: the facade moved by a known similarity into UTM (large coordinates), GCPs given by
their pixels in the COLMAP images with 1 px noise, triangulated, fitted, checked."""

import contextlib
import io
import json

import numpy as np
import pytest
from conftest import ROOT

from thermal_twin.thermal_addon.app.cli import main
from thermal_twin.thermal_addon.errors import InputError
from thermal_twin.thermal_addon.georeference import Similarity, fit, umeyama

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
    from thermal_twin.thermal_addon.colmap_io import read_model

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
    fixed = TRUTH.matrix().tolist()
    code, r = _georeference(_survey(tmp_path, crs="EPSG:32633", transform=fixed))
    assert code == 0 and r["scale"] == pytest.approx(TRUTH.scale) and r["sources"] == ["transform"]


@pytest.mark.blender
def test_a_bake_reports_its_georeference(tmp_path):
    """The twin of a georeferenced survey says its CRS and the map into it (the files stay in the
    reconstruction frame)."""
    tiny = ROOT / "sample_scenes" / "tiny" / "pinhole"
    text = (tiny / "survey.toml").read_text()
    for key in ("colmap/sparse/0", "mesh.obj", "thermal"):
        text = text.replace(f'"{key}"', f'"{tiny / key}"')
    fixed = TRUTH.matrix().tolist()
    (tmp_path / "survey.toml").write_text(text + f'\n[georeference]\ncrs = "EPSG:25832"\ntransform = {fixed}\n')
    out = tmp_path / "twin"
    assert main(["bake", str(tmp_path / "survey.toml"), "--out", str(out), "--resolution", "32",
                 "--engine", "projection"]) == 0
    geo = json.loads((out / "report.json").read_text())["georeference"]
    assert geo["crs"] == "EPSG:25832" and np.allclose(geo["matrix"], fixed)
    assert np.all(np.array(geo["local_offset"]) % 1000 == 0)
