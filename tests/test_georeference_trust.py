"""Georeferencing a stranger can trust: the facade survey moved into UTM 33N by random similarities
(scale 0.3 to 3, any heading, 2 to 5 degrees of tilt), 8 control points and 3 check points, one
control point 1 to 3 m wrong. The blunder is found in every placement, the fit is right within the
noise, and the CRS, the GCP file and the IFC are checked by independent readers (pyproj,
IfcOpenShell's geolocation)."""

import re

import numpy as np
import pytest
from conftest import ROOT
from test_georeference import GCPS, _georeference, _rotation, _survey

from thermal_twin.thermal_addon.app.cli import main
from thermal_twin.thermal_addon.geo.georeference import Similarity, fit

FACADE = ROOT / "sample_scenes" / "facade"
CONTROL = [n for n in GCPS if not n.startswith("check")]
CHECKS = {"check_1": GCPS["check_1"], "check_2": GCPS["check_2"], "check_3": (2.5, -0.6, 0.0)}
MARGIN_PX = 50


def _model():
    from thermal_twin.thermal_addon.io.colmap import read_model

    return read_model(FACADE / "colmap" / "sparse" / "0")


def random_similarity(rng) -> Similarity:
    heading = _rotation([0, 0, 1], rng.uniform(0, 360))
    axis = rng.normal(size=2)
    tilt = _rotation([axis[0], axis[1], 0.0], rng.uniform(2, 5))
    translation = np.array([rng.uniform(3e5, 7e5), rng.uniform(4.6e6, 5.6e6), rng.uniform(50, 800)])
    return Similarity(float(rng.uniform(0.3, 3.0)), tilt @ heading, translation)


def _clicks(local, poses, rng, noise_px):
    """(image name, px, py) of the point in every image that sees it well inside the frame."""
    out = []
    for name, pose, camera in poses:
        x = pose.apply(np.asarray(local, float)[None])
        xy = camera.img_from_cam(x)[0]
        if x[0, 2] <= 0 or not np.all(np.isfinite(xy)):
            continue
        if MARGIN_PX < xy[0] < camera.width - MARGIN_PX and MARGIN_PX < xy[1] < camera.height - MARGIN_PX:
            out.append((name, *(xy + rng.normal(0, noise_px, 2))))
    return out


def write_gcps(path, truth: Similarity, rng, blunder: str, blunder_m: float, noise_px=0.5, by_pixels=True,
               poses=None, markers=None):
    """The GCP file a surveyor would write: surveyed CRS coordinates, and the markers' pixels (or
    their exact reconstruction-frame positions). `blunder`'s surveyed coordinates are off by
    `blunder_m` metres in a random direction."""
    if poses is None:
        model = _model()
        poses = [(im.name, im.cam_from_world, model.cameras[im.camera_id])
                 for im in sorted(model.images.values(), key=lambda im: im.name)]
    rows = ["name,easting,northing,height,role," + ("image,px,py" if by_pixels else "x,y,z")]
    for name, local in (markers or {**{n: GCPS[n] for n in CONTROL}, **CHECKS}).items():
        world = truth.apply(np.array(local, float)[None])[0]
        if name == blunder:
            d = rng.normal(size=3)
            world = world + blunder_m * d / np.linalg.norm(d)
        role = "check" if name in CHECKS else "control"
        head = f"{name},{world[0]:.4f},{world[1]:.4f},{world[2]:.4f},{role}"
        if by_pixels:
            clicks = _clicks(local, poses, rng, noise_px)
            assert len(clicks) >= 3, name
            rows += [f"{head},{image},{px:.3f},{py:.3f}" for image, px, py in clicks]
        else:
            rows.append(f"{head},{local[0]},{local[1]},{local[2]}")
    path.write_text("\n".join(rows) + "\n")


def survey(tmp_path, **geo):
    return _survey(tmp_path, **geo)


def georeference(survey_path):
    return _georeference(survey_path)


def _assert_fit(r, truth: Similarity, blunder: str):
    assert [o["name"] for o in r["outliers"]] == [blunder]
    got = Similarity(r["scale"], np.array(r["rotation"]), np.array(r["translation"]))
    assert got.angle_to(truth) < 0.02  # degrees
    assert abs(got.scale / truth.scale - 1) < 200e-6
    assert set(r["check_errors"]) == set(CHECKS)
    assert max(e["error_m"] for e in r["check_errors"].values()) < 0.03 * truth.scale
    # every kept control point reports its residual and its residual against the fit of the others
    # (on the pixels, a point's 3D residual need not be below its left-out one: the fit weighs the
    # directions the images measured, not the triangulated point's)
    assert set(r["residuals"]) == set(CONTROL) - {blunder}
    assert all(e["error_m"] < 0.05 * truth.scale and e["loo_error_m"] < 0.05 * truth.scale
               for e in r["residuals"].values())
    return got


@pytest.mark.parametrize("by_pixels", [True, False], ids=["clicked, 0.5 px noise", "exact 3D, no noise"])
def test_a_blunder_is_found_in_every_random_placement(tmp_path, by_pixels):
    """20 placements each: the blunder named, rotation within 0.02 deg, scale within 200 ppm, check
    points within 3 cm x scale."""
    rng = np.random.default_rng(2029 if by_pixels else 3029)
    worst = {"deg": 0.0, "ppm": 0.0, "check": 0.0}
    for k in range(20):
        truth = random_similarity(rng)
        blunder = CONTROL[int(rng.integers(len(CONTROL)))]
        folder = tmp_path / f"p{k}"
        folder.mkdir()
        write_gcps(folder / "gcps.csv", truth, rng, blunder, float(rng.uniform(1, 3)), by_pixels=by_pixels,
                   noise_px=0.5 if by_pixels else 0.0)
        code, r = georeference(survey(folder, crs="EPSG:32633", gcps=str(folder / "gcps.csv")))
        assert code == 0, k
        got = _assert_fit(r, truth, blunder)
        worst["deg"] = max(worst["deg"], got.angle_to(truth))
        worst["ppm"] = max(worst["ppm"], abs(got.scale / truth.scale - 1) * 1e6)
        worst["check"] = max(worst["check"], max(e["error_m"] for e in r["check_errors"].values()) / truth.scale)
    print(f"worst of 20: {worst['deg']:.4f} deg, {worst['ppm']:.1f} ppm, check {worst['check'] * 100:.2f} cm x scale")


def test_the_least_squares_trap_of_the_issue_is_not_fallen_into():
    """Exact positions, a 2 m blunder that a first least-squares fit spreads over every point (its
    own residual smaller than a 3-MAD cut-off of the others): the deleted residuals find it."""
    rng = np.random.default_rng(11)
    pts = np.array([GCPS[n] for n in CONTROL], float)
    for _ in range(50):
        truth = random_similarity(rng)
        world = truth.apply(pts)
        bad = int(rng.integers(len(pts)))
        d = rng.normal(size=3)
        world[bad] += 2.0 * d / np.linalg.norm(d)
        result = fit([(n, p, w, "control") for n, p, w in zip(CONTROL, pts, world)], ["gcps"])
        assert [o["name"] for o in result.outliers] == [CONTROL[bad]]
        assert result.outliers[0]["error_m"] == pytest.approx(2.0, abs=1e-6)
        # exact up to the angle's own float64 resolution (an arccos near 1: ~1e-6 degrees)
        assert result.transform.angle_to(truth) < 1e-5


def test_points_that_cannot_tell_a_blunder_are_refused_not_guessed():
    """Four control points, one 2 m wrong in a direction a similarity of three of them absorbs:
    two fits explain the points equally well, so the command says so instead of choosing."""
    from thermal_twin.thermal_addon.base.errors import InputError

    pts = np.array([[0, 0, 0], [10, 0, 0], [0, 8, 0], [10, 8, 1.0]])
    truth = Similarity(1.0, np.eye(3), np.array([500000.0, 5.4e6, 100.0]))
    world = truth.apply(pts)
    # the 4th point turned about the line through the 2nd and 3rd: its distances to them are kept,
    # so the fit of (2, 3, 4) is exact, and so is the fit of (1, 2, 3)
    axis = world[2] - world[1]
    turn = _rotation(axis, 12.0)
    world[3] = world[1] + turn @ (world[3] - world[1])
    assert np.linalg.norm(world[3] - truth.apply(pts[3:])[0]) > 1.0
    pairs = [(f"p{k}", p, w, "control") for k, (p, w) in enumerate(zip(pts, world))]
    with pytest.raises(InputError, match="cannot tell a blunder"):
        fit(pairs, ["gcps"])
    # with three points no blunder can be found: the fit says so
    assert "cannot be found" in fit(pairs[:3], ["gcps"]).warnings[0]


def test_gcps_clicked_in_the_thermal_images_fit_through_the_rig(tmp_path):
    """Markers clicked in the thermal frames (a heated target): each ray through the thermal
    camera's exact FULL_OPENCV model and the rig (5 cm, 0.5 deg off the RGB camera)."""
    from thermal_twin.thermal_addon.bake.pairing import pair_views
    from thermal_twin.thermal_addon.survey.schema import load_survey

    rng = np.random.default_rng(5)
    truth = random_similarity(rng)
    (tmp_path / "gcps.csv").write_text("")  # the survey names it; the clicks come from its views
    path = survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv"))
    views = pair_views(load_survey(path), _model())[0]
    poses = [(v.image_path.name, v.thermal_from_world, v.camera) for v in views]
    assert all(v.camera.model == "FULL_OPENCV" for v in views)
    write_gcps(tmp_path / "gcps.csv", truth, rng, "door", 1.5, poses=poses)
    code, r = georeference(path)
    assert code == 0
    _assert_fit(r, truth, "door")
    assert r["sources"] == ["gcps"]


TRUTH_33 = Similarity(1.37, _rotation([0.1, -0.05, 1.0], 37.0), np.array([512345.678, 5401234.567, 312.5]))


def _clean_gcps(tmp_path):
    write_gcps(tmp_path / "gcps.csv", TRUTH_33, np.random.default_rng(3), blunder="", blunder_m=0.0)
    return tmp_path / "gcps.csv"


@pytest.mark.parametrize("crs, what", [("EPSG:4326", "Geographic 2D CRS"), ("EPSG:4978", "Geocentric CRS"),
                                       ("EPSG:5703", "Vertical CRS"), ("EPSG:2263", "US survey foot")])
def test_a_crs_a_twin_cannot_live_in_is_refused(tmp_path, capsys, crs, what):
    gcps = _clean_gcps(tmp_path)
    code, _ = georeference(survey(tmp_path, crs=crs, gcps=str(gcps)))
    err = capsys.readouterr().err
    assert code == 2 and crs in err and what in err and "survey.toml" in err
    # thermal check refuses it too, before any bake
    assert main(["check", str(tmp_path / "survey.toml")]) == 2
    assert crs in capsys.readouterr().err


def test_positions_outside_the_crs_area_are_named_with_their_zone(tmp_path):
    """The real DJI flight (near 113.3 E, 23.1 N: UTM zone 49N) fitted into zone 33N: accepted
    today at scale 49.3 instead of 20.6 with nothing said. The warning names the zone the GPS
    positions are in; pyproj's own zone arithmetic is the reference."""
    from conftest import dataset

    data = dataset("dji_m2ea_nadir")
    path = tmp_path / "survey.toml"
    body = (f'[reconstruction]\ncolmap = "{data / "colmap_sparse"}"\n[thermal]\nimages = "{data / "images"}"\n'
            'pairing = "colmap"\nformat = "dji_rjpeg"\n[georeference]\ngps = "exif"\n')
    path.write_text(body + 'crs = "EPSG:32633"\n')
    code, r = georeference(path)
    assert code == 0
    (warning,) = [w for w in r["warnings"] if "area of use" in w]
    assert "33 of 33 GPS positions" in warning and "EPSG:32633" in warning and "EPSG:32649" in warning
    from pyproj.aoi import AreaOfInterest
    from pyproj.database import query_utm_crs_info

    zones = query_utm_crs_info(datum_name="WGS 84", area_of_interest=AreaOfInterest(113.3, 23.0, 113.4, 23.1))
    assert "32649" in {z.code for z in zones}
    path.write_text(body + 'crs = "auto-utm"\n')
    code, r = georeference(path)
    assert code == 0 and r["crs"] == "EPSG:32649" and not r["warnings"]
    # GCPs whose eastings put them 300 km west of the zone they are given in
    gcps = tmp_path / "gcps.csv"
    write_gcps(gcps, Similarity(TRUTH_33.scale, TRUTH_33.rotation, np.array([180000.0, 5401234.567, 312.5])),
               np.random.default_rng(3), blunder="", blunder_m=0.0)
    code, r = georeference(survey(tmp_path, crs="EPSG:32634", gcps=str(gcps)))
    assert code == 0
    (warning,) = [w for w in r["warnings"] if "area of use" in w]
    assert "11 of 11 ground control points" in warning and "EPSG:32633" in warning
    write_gcps(gcps, TRUTH_33, np.random.default_rng(3), blunder="", blunder_m=0.0)
    code, r = georeference(survey(tmp_path, crs="EPSG:32634", gcps=str(gcps)))
    assert code == 0 and not r["warnings"]
    from pyproj import Transformer

    # Web Mercator: projected and metric by name, but its lengths are 1/cos(lat) off at 48.7 deg N
    mercator = TRUTH_33.translation.copy()
    mercator[:2] = Transformer.from_crs("EPSG:32633", "EPSG:3857", always_xy=True).transform(*mercator[:2])
    (tmp_path / "gcps.csv").write_text("")
    write_gcps(tmp_path / "gcps.csv", Similarity(TRUTH_33.scale, TRUTH_33.rotation, mercator),
               np.random.default_rng(3), blunder="", blunder_m=0.0)
    code, r = georeference(survey(tmp_path, crs="EPSG:3857", gcps=str(gcps)))
    assert code == 0
    (warning,) = [w for w in r["warnings"] if "scales lengths" in w]
    lat = float(warning.split("latitude ")[1].split(")")[0])
    lat_truth = Transformer.from_crs("EPSG:3857", "EPSG:4326", always_xy=True).transform(*mercator[:2])[1]
    assert lat == pytest.approx(lat_truth, abs=0.05)  # the survey's centre, not the origin's
    k = float(warning.split("scales lengths by ")[1].split()[0])
    assert k == pytest.approx(1 / np.cos(np.radians(lat)), rel=0.01)  # Web Mercator's sec(latitude)


def _rewrite(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


def test_a_gcp_file_as_people_write_it(tmp_path, capsys):
    """Excel's UTF-8 BOM, semicolons with decimal commas, spaces after commas, headers in any case:
    all read as the plain file; a duplicated row is one click; wrong columns say what was found."""
    gcps = _clean_gcps(tmp_path)
    path = survey(tmp_path, crs="EPSG:32633", gcps=str(gcps))
    plain = georeference(path)[1]
    text = gcps.read_text()
    variants = {
        "bom": "\ufeff" + text,
        "spaces": text.replace(",", ", "),
        "case": text.replace("name,easting,northing,height,role,image,px,py",
                             "Name,EASTING,Northing,Height,Role,Image,PX,Py"),
        "semicolon": re.sub(r"(\d)\.(\d)", r"\1,\2", text.replace(",", ";")),  # European Excel
        "duplicated row": "\n".join(text.splitlines() + text.splitlines()[3:4]) + "\n",
    }
    for label, body in variants.items():
        gcps.write_bytes(body.encode("utf-8"))
        code, r = georeference(path)
        assert code == 0, label
        assert r["scale"] == pytest.approx(plain["scale"], rel=1e-9), label
        assert np.allclose(r["translation"], plain["translation"], atol=1e-6), label
    gcps.write_text("id;east;north;up\na;1;2;3\n")
    assert georeference(path)[0] == 2
    err = capsys.readouterr().err
    assert "the header found is name, easting, northing, up" in err and "gcps.csv" in err


@pytest.mark.parametrize("case, message", [
    ("nan", "not a finite number in x, y, z"),
    ("inf", "not a finite number in easting"),
    ("double click", "clicked twice"),
    ("ragged", "fields, the header has"),
])
def test_bad_gcp_rows_name_the_line(tmp_path, capsys, case, message):
    gcps = tmp_path / "gcps.csv"
    if case in ("nan", "inf"):
        write_gcps(gcps, TRUTH_33, np.random.default_rng(3), "", 0.0, by_pixels=False)
        _rewrite(gcps, lambda lines: lines[:2] + [",".join(lines[2].split(",")[:-1] + ["nan"]) if case == "nan"
                                                  else lines[2].replace(lines[2].split(",")[1], "inf")] + lines[3:])
    else:
        write_gcps(gcps, TRUTH_33, np.random.default_rng(3), "", 0.0)
        if case == "double click":
            def again(lines):  # the first click of the file, 4 px lower: clicked twice in one image
                head, py = lines[1].rsplit(",", 1)
                return lines + [f"{head},{float(py) + 4}"]

            _rewrite(gcps, again)
        else:
            _rewrite(gcps, lambda lines: lines[:2] + [lines[2] + ",7"] + lines[3:])
    code, _ = georeference(survey(tmp_path, crs="EPSG:32633", gcps=str(gcps)))
    err = capsys.readouterr().err
    assert code == 2 and "line " in err and message in err and "gcps.csv" in err and "Traceback" not in err


def test_a_ragged_transform_and_coincident_points_are_named(tmp_path, capsys):
    bad = TRUTH_33.matrix().tolist()
    bad[2] = bad[2][:3]
    text = (FACADE / "survey.toml").read_text()
    path = tmp_path / "survey.toml"
    path.write_text(text + f"\n[georeference]\ncrs = \"EPSG:32633\"\ntransform = {bad}\n")
    assert main(["georeference", str(path)]) == 2
    err = capsys.readouterr().err
    assert "4 rows of 4 numbers" in err and "4 x 4 x 3 x 4" in err
    from thermal_twin.thermal_addon.base.errors import InputError

    p = np.ones(3)
    with pytest.raises(InputError, match="coincide"):
        fit([(f"p{k}", p, p * k, "control") for k in range(4)], ["gcps"])


def test_check_names_a_gcp_image_the_model_does_not_have(tmp_path, capsys):
    gcps = _clean_gcps(tmp_path)
    _rewrite(gcps, lambda lines: [lines[0]] + [lines[1].replace("IMG_", "NOPE_")] + lines[2:])
    assert main(["check", str(survey(tmp_path, crs="EPSG:32633", gcps=str(gcps)))]) == 2
    err = capsys.readouterr().err
    assert "no image 'NOPE_" in err and "gcps.csv" in err


def test_the_ifc_lands_where_the_twin_is(tmp_path):
    """inspection.ifc read back by IfcOpenShell's own geolocation: every vertex of a component
    (written in the CRS less the local offset) comes back at its CRS position within 1 cm. The file's
    lengths are millimetres, so its IfcMapConversion scale is 0.001 (it was 1: 600 km off)."""
    from types import SimpleNamespace

    import ifcopenshell
    import ifcopenshell.geom
    import ifcopenshell.util.geolocation as geolocation
    import ifcopenshell.util.placement
    import ifcopenshell.util.shape

    from thermal_twin.thermal_addon.report.ifc import write_minimal

    crs_points = TRUTH_33.apply(np.array([[x, y, z] for x in (0, 12) for y in (-1.2, 0) for z in (0, 7)], float))
    offset = np.floor(crs_points.mean(axis=0) / 1000) * 1000
    tris = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                     [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    comp = SimpleNamespace(name="wall", type="wall")
    write_minimal(tmp_path / "inspection.ifc", [comp], {}, {"wall": (crs_points - offset, tris)},
                  georeference={"crs": "EPSG:32633", "crs_name": "WGS 84 / UTM zone 33N", "local_offset": offset})
    model = ifcopenshell.open(str(tmp_path / "inspection.ifc"))
    (proxy,) = model.by_type("IfcBuildingElementProxy")
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    settings.set("convert-back-units", True)  # the file's own length unit, as a viewer reads it
    shape = ifcopenshell.geom.create_shape(settings, proxy)
    verts = np.asarray(shape.geometry.verts, float).reshape(-1, 3)
    got = np.array([geolocation.auto_xyz2enh(model, *v) for v in verts])
    for p in crs_points:
        assert np.min(np.linalg.norm(got - p, axis=1)) < 0.01
    assert len(got) >= 8


def test_the_shipped_example_gcp_file_georeferences_the_sample_facade(tmp_path):
    """docs/gcps_example.csv (the facade placed by TRUTH_33, three clicks per marker) is what the
    docs point to: it must fit."""
    code, r = georeference(survey(tmp_path, crs="EPSG:32633", gcps=str(ROOT / "docs" / "gcps_example.csv")))
    assert code == 0 and r["outliers"] == []
    got = Similarity(r["scale"], np.array(r["rotation"]), np.array(r["translation"]))
    assert got.angle_to(TRUTH_33) < 0.02 and abs(got.scale / TRUTH_33.scale - 1) < 200e-6


def _thermal_poses(tmp_path):
    from thermal_twin.thermal_addon.bake.pairing import pair_views
    from thermal_twin.thermal_addon.survey.schema import load_survey

    (tmp_path / "gcps.csv").write_text("")
    path = survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv"))
    views = pair_views(load_survey(path), _model())[0]
    return path, [(v.image_path.name, v.thermal_from_world, v.camera) for v in views]


def test_markers_nearly_on_a_line_are_refused_not_fitted(tmp_path, capsys):
    """Six markers along the wall at 3 m, 1 cm off their line, clicked with 0.5 px noise: the
    rotation about the line is the noise's to choose (a stranger's fit came out 5.5 degrees off,
    with exit 0 and a 6 mm RMS). Refused, with how well the layout fixes the rotation."""
    rng = np.random.default_rng(8)
    line = {f"m{k}": (1.0 + 2.0 * k, 0.01 * (-1) ** k, 3.0) for k in range(6)}
    write_gcps(tmp_path / "gcps.csv", random_similarity(rng), rng, "", 0.0, markers=line)
    path = survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv"))
    assert georeference(path)[0] == 2
    err = capsys.readouterr().err
    assert "fix the rotation only to" in err and "nearly on a line" in err and "gcps.csv" in err
    assert main(["check", str(path)]) == 2 and "fix the rotation" in capsys.readouterr().err
    # the same markers with two more well off the line: fitted, and the layout's precision reported
    line.update({"up": (6.0, 0.0, 6.5), "ground": (6.0, -1.5, 0.0)})
    truth = random_similarity(rng)
    write_gcps(tmp_path / "gcps.csv", truth, rng, "", 0.0, markers=line)
    code, r = georeference(path)
    assert code == 0 and r["outliers"] == [] and r["precision"]["judged_on"] == "px"
    got = Similarity(r["scale"], np.array(r["rotation"]), np.array(r["translation"]))
    assert got.angle_to(truth) < 3 * max(r["precision"]["rotation_deg"], 0.005)


def test_four_clean_markers_are_fitted_in_every_placement(tmp_path):
    """Four well-spread clean markers: never refused as an undecidable blunder, never a point left
    out (the metres floor once called a clean marker 5.1 cm off the other three a blunder)."""
    rng = np.random.default_rng(44)
    four = {n: GCPS[n] for n in ("wall_sw", "wall_ne", "balcony", "ground_e")}
    for k in range(8):
        truth = random_similarity(rng)
        write_gcps(tmp_path / "gcps.csv", truth, rng, "", 0.0, markers=four)
        code, r = georeference(survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv")))
        assert code == 0 and r["outliers"] == [], k
        got = Similarity(r["scale"], np.array(r["rotation"]), np.array(r["translation"]))
        assert got.angle_to(truth) < 0.05, k


@pytest.mark.parametrize("noise_px", [0.5, 1.0])
def test_clean_markers_clicked_in_small_thermal_frames_are_all_kept(tmp_path, noise_px):
    """640 x 512 thermal clicks: a marker 13 m away is 10 to 20 cm off in depth from its clicks
    alone, so judged in metres clean markers were dropped; judged on their pixels none is, and a
    1.5 m blunder still is."""
    path, poses = _thermal_poses(tmp_path)
    rng = np.random.default_rng(int(noise_px * 10))
    for k in range(4):
        truth = random_similarity(rng)
        write_gcps(tmp_path / "gcps.csv", truth, rng, "", 0.0, noise_px=noise_px, poses=poses)
        code, r = georeference(path)
        assert code == 0 and r["outliers"] == [], (k, r and r["outliers"])
        blunder = CONTROL[k]
        write_gcps(tmp_path / "gcps.csv", truth, rng, blunder, 1.5, noise_px=noise_px, poses=poses)
        code, r = georeference(path)
        assert code == 0 and [o["name"] for o in r["outliers"]] == [blunder], k


def test_a_blunder_in_a_check_point_is_said(tmp_path):
    rng = np.random.default_rng(9)
    truth = random_similarity(rng)
    write_gcps(tmp_path / "gcps.csv", truth, rng, "check_3", 1.0)
    code, r = georeference(survey(tmp_path, crs="EPSG:32633", gcps=str(tmp_path / "gcps.csv")))
    assert code == 0 and r["outliers"] == []
    (warning,) = [w for w in r["warnings"] if "check point" in w]
    assert "'check_3'" in warning and r["check_errors"]["check_3"]["error_m"] == pytest.approx(1.0, abs=0.05)


def test_excel_separator_line_and_empty_rows_are_read(tmp_path):
    gcps = _clean_gcps(tmp_path)
    path = survey(tmp_path, crs="EPSG:32633", gcps=str(gcps))
    plain = georeference(path)[1]
    lines = gcps.read_text().replace(",", ";").splitlines()
    gcps.write_text("sep=;\n" + "\n".join(lines[:5] + [";;;;;;;"] + lines[5:]) + "\n")
    code, r = georeference(path)
    assert code == 0 and r["scale"] == pytest.approx(plain["scale"], rel=1e-12)


def test_coincident_control_points_are_named_as_such():
    from thermal_twin.thermal_addon.base.errors import InputError

    a, b = np.zeros(3), np.array([10.0, 0, 0])
    pairs = [("A", a, a, "control"), ("B", a, a + 0.01, "control"), ("C", b, b, "control")]
    with pytest.raises(InputError, match="'A', 'B' are at one place"):
        fit(pairs, ["gcps"])
