"""`thermal validate`: held-out views predicted by the twin of the others, checked against what the
error must be (the facade's sensor noise), a planted offset on real DJI views, and the pure parts."""

import json

import cv2
import numpy as np
import pytest
from conftest import ROOT, dataset

from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.inspection.validation import (
    chosen_views,
    holdout_indices,
    residual_picture,
    residual_summary,
)
from thermal_twin.thermal_addon.radiometry.offsets import predicted_offset


def test_held_out_views_are_spread_and_named():
    assert holdout_indices(33, 8) == [0, 5, 9, 14, 18, 23, 27, 32]
    names = [f"IMG_{k:04d}" for k in range(5)]
    assert chosen_views(names, None, "IMG_0003, 1") == [1, 3]
    with pytest.raises(InputError, match="no view 'IMG_0009'"):
        chosen_views(names, None, "IMG_0009")
    with pytest.raises(InputError, match="needs others"):
        chosen_views(names, 5, None)
    with pytest.raises(InputError, match="every view"):
        chosen_views(names, None, "0,1,2,3,4")


def test_residual_figures_and_picture():
    d = np.array([[1.0, -3.0], [np.nan, 2.0]])
    s = residual_summary(d)
    assert s["pixels"] == 3 and s["mean_abs"] == pytest.approx(2.0) and s["median_abs"] == pytest.approx(2.0)
    assert s["rmse"] == pytest.approx(np.sqrt(14 / 3)) and s["offset"] == pytest.approx(0.0)
    img = residual_picture(np.array([[0.0, 5.0, -5.0, np.nan]]), limit=5.0)
    assert img[0, 0].tolist() == [255, 255, 255]  # white at zero (BGR)
    assert img[0, 1].tolist() == [0, 0, 255] and img[0, 2].tolist() == [255, 0, 0]  # red above, blue below
    assert img[0, 3].tolist() == [96, 96, 96]


def test_drift_predicts_a_view_left_out_of_the_fit():
    """The drift of the other views at a left-out view's capture time: exact on a ramp between
    shutter corrections (linear there), half the reset's jump for the shot next to one, the
    mean of shots in the same second, and held at the first and last shot outside them."""
    t = np.arange(0.0, 91.0, 3.0)
    drift = 1.8 - 0.12 * (t % 30.0)  # a ramp reset every 30 s: 1.8 C at 0, 30, 60, 90 s
    k = 5  # 15 s, inside the first ramp
    others = np.delete(np.arange(t.size), k)
    assert predicted_offset(drift[others], t[others], t[k]) == pytest.approx(drift[k], abs=1e-12)
    k = 10  # 30 s, the reset: its neighbours are 27 s (-1.44, the ramp's end) and 33 s (1.44)
    others = np.delete(np.arange(t.size), k)
    assert drift[k] == pytest.approx(1.8) and predicted_offset(drift[others], t[others], t[k]) == pytest.approx(0.0)
    # not estimated views (NaN) are not part of the drift; nothing known predicts the level
    with_gap = drift.copy()
    with_gap[8] = np.nan
    assert predicted_offset(with_gap, t, 24.0) == pytest.approx(drift[8], abs=1e-12)  # the ramp's line
    assert predicted_offset(np.full(3, np.nan), t[:3], 1.0) == 0.0
    assert predicted_offset([1.0, 3.0, 5.0], [0.0, 0.0, 10.0], 5.0) == pytest.approx(3.5)  # 0 s: mean 2
    assert predicted_offset(drift, t, 500.0) == pytest.approx(drift[-1])  # held, not extrapolated
    assert predicted_offset(drift, t, -5.0) == pytest.approx(drift[0])


def _dji_survey(path, sparse, images: str, fmt: str, harmonise: str):
    """A survey of DJI views in degrees C beside terrain.obj, at 512^2 (the real-view tests)."""
    path.write_text(f"""name = "{path.stem}"
[reconstruction]
colmap = "{sparse}"
mesh = "terrain.obj"
[thermal]
images = "{images}"
pairing = "colmap"
format = "{fmt}"
values = "celsius"
harmonise = "{harmonise}"
[bake]
resolution = 512
fusion = "median"
max_incidence_deg = 70
edge_margin_px = 2
""")
    return path


def _validate(args):
    from thermal_twin.thermal_addon.app.cli import main

    return main(["validate", *args])


@pytest.mark.blender
def test_facade_held_out_views_err_by_the_sensor_noise(tmp_path):
    """The facade's geometry and camera model are exact, so a held-out view differs from the twin
    of the others by its own noise: 0.05 C = 5 counts (slope 0.01 C per count), whose median
    absolute value is 0.674 sigma = 3.37 counts."""
    out = tmp_path / "val"
    survey = ROOT / "sample_scenes" / "facade" / "survey.toml"
    assert _validate([str(survey), "--out", str(out), "--views", "IMG_0005_T,IMG_0030_T", "--resolution", "1024",
                      "--engine", "projection"]) == 0
    v = json.loads((out / "validation.json").read_text())
    sigma = json.loads((survey.parent / "truth.json").read_text())["noise_sigma_c"] / 0.01
    assert v["units"] == "raw" and v["held_out"] == ["IMG_0005_T", "IMG_0030_T"]
    for row in v["per_view"]:
        assert 0.95 * 0.674 * sigma < row["twin"]["median_abs"] < 1.2 * 0.674 * sigma, row
        assert abs(row["twin"]["offset"]) < 0.2 * sigma  # no bias
        assert row["covered_fraction"] > 0.3
    report = json.loads((out / "report.json").read_text())
    assert report["validation"]["pooled"] == v["pooled"]
    html = (out / "report.html").read_text()
    assert "Validation: held-out views" in html and html.count("data:image/png;base64,") >= 4
    picture = cv2.imread(str(out / "residual_IMG_0005_T.png"))
    assert picture.shape == (512, 640, 3)
    # `thermal report` on the folder (new thresholds, say) keeps the held-out views' section
    from thermal_twin.thermal_addon.app.cli import main

    assert main(["report", str(out)]) == 0
    assert json.loads((out / "report.json").read_text())["validation"]["pooled"] == v["pooled"]
    html = (out / "report.html").read_text()
    assert "Validation: held-out views" in html and html.count("data:image/png;base64,") >= 4


@pytest.mark.blender
def test_a_planted_offset_on_real_views_is_found(tmp_path):
    """Ten real DJI views in degrees C (dji-thermal-cli), one of them made 3 C warmer: the offset
    model finds +3 C in the bake, and the held-out twin reads 3 C below that view."""
    from dji_thermal_cli import api

    from thermal_twin.thermal_addon.geo.reconstruct import terrain_from_model

    sparse = dataset("dji_m2ea_nadir", "colmap_sparse")
    images = tmp_path / "celsius"
    images.mkdir()
    files = sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[8:18]
    planted = files[4].stem
    for f in files:
        t = np.asarray(api.measure(f, unit="C").temperature, np.float32)
        np.save(images / f"{f.stem}.npy", t + (3.0 if f.stem == planted else 0.0))
    terrain_from_model(sparse, tmp_path / "terrain.obj")
    survey = _dji_survey(tmp_path / "survey.toml", sparse, "celsius", "npy", "offset")
    out = tmp_path / "val"
    assert _validate([str(survey), "--out", str(out), "--views", f"{planted},{files[1].stem}",
                      "--engine", "projection"]) == 0
    report = json.loads((out / "report.json").read_text())
    offsets = {r["name"]: r["offset"] for r in report["views"]["used"]}
    assert len(offsets) == 10  # the 23 COLMAP images without a file here are left out, with warnings
    others = np.median([o for name, o in offsets.items() if name != planted])
    assert offsets[planted] - others == pytest.approx(3.0, abs=0.3)
    rows = {r["view"]: r for r in report["validation"]["per_view"]}
    # held out, the planted view reads as far above the twin of the others as the offset model put
    # it above the consensus in the bake (two estimates of one offset, from different samples)
    assert rows[planted]["twin"]["offset"] == pytest.approx(-offsets[planted], abs=0.5)
    assert abs(rows[files[1].stem]["twin"]["offset"]) < 1.0
    assert rows[planted]["own_offset_removed"]["mean_abs"] < rows[planted]["twin"]["mean_abs"]


@pytest.mark.blender
def test_point_twin_held_out_views_err_by_the_sensor_noise(tmp_path):
    """validate on a point twin (the facade cloud at 2 cm): the held-out view against the points
    of the other views' twin it sees, per pixel; the median error is the view's own noise."""
    from sample_scenes.facade_points.generate import generate

    generate(tmp_path / "cloud", 0.02)
    out = tmp_path / "val"
    assert _validate([str(tmp_path / "cloud" / "survey.toml"), "--out", str(out), "--views",
                      "IMG_0005_T,IMG_0030_T"]) == 0
    v = json.loads((out / "validation.json").read_text())
    sigma = 0.05 / 0.01  # counts
    assert v["target"] == "points" and v["held_out"] == ["IMG_0005_T", "IMG_0030_T"]
    for row in v["per_view"]:
        assert 0.95 * 0.674 * sigma < row["twin"]["median_abs"] < 1.2 * 0.674 * sigma, row
        assert row["twin"]["pixels"] > 100000
    assert (out / "points.ply").is_file() and (out / "residual_IMG_0030_T.png").is_file()
    assert json.loads((out / "report.json").read_text())["validation"]["pooled"] == v["pooled"]


@pytest.mark.blender
def test_shading_on_real_views_predicts_held_out_views_better_than_offsets(tmp_path):
    """Twelve real DJI R-JPEGs (EXIF capture times) with harmonise = "shading" and = "smooth":
    the shading predicted for two held-out views from their neighbours in time takes their
    error below what the predicted offset alone leaves, and every view's shading is reported."""
    from thermal_twin.thermal_addon.geo.reconstruct import terrain_from_model

    sparse = dataset("dji_m2ea_nadir", "colmap_sparse")
    images = tmp_path / "images"
    images.mkdir()
    files = sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[4:16]
    for f in files:
        (images / f.name).symlink_to(f)
    terrain_from_model(sparse, tmp_path / "terrain.obj")
    held = f"{files[3].stem},{files[8].stem}"
    pooled = {}
    for mode in ("smooth", "shading"):
        survey = _dji_survey(tmp_path / f"{mode}.toml", sparse, "images", "dji_rjpeg", mode)
        out = tmp_path / mode
        assert _validate([str(survey), "--out", str(out), "--views", held, "--engine", "projection"]) == 0
        report = json.loads((out / "report.json").read_text())
        used = report["views"]["used"]
        assert len(used) == 12
        v = report["validation"]
        pooled[mode] = v["pooled"]["predicted"]["mean_abs"]
        if mode == "shading":
            assert all(len(r["shading"]) == 5 and np.all(np.isfinite(r["shading"])) for r in used)
            assert all(len(r["predicted_shading"]) == 5 for r in v["per_view"])
        else:
            assert all(r["shading"] == [] for r in used) and "predicted_shading" not in v["per_view"][0]
    assert pooled["shading"] < 0.9 * pooled["smooth"], pooled  # measured: 0.70 against 0.91 C
