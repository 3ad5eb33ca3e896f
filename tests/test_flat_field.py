"""A flat field common to a camera's views (a lens's radial fall-off, flat_field.py): estimated with
the offsets where the views show one, left out where they do not (no fall-off, or each shot's own).

The truth is planted: a synthetic nadir survey (numpy, no bake) for the estimator and its rule,
and the tiny survey's rendered views with a radial fall-off of 0.4 C at the corners for the bake,
its report and validate's prediction of a held-out view."""

import json

import cv2
import numpy as np
import pytest
from conftest import TINY, run, tiny_survey_copy

from thermal_twin.thermal_addon.io import outputs
from thermal_twin.thermal_addon.radiometry import flat_field
from thermal_twin.thermal_addon.radiometry.flat_field import (
    RadialSamples,
    fit_flat_field,
    flat_field_line,
    flat_image,
    radial_terms,
)
from thermal_twin.thermal_addon.radiometry.harmonise import harmonise_samples
from thermal_twin.thermal_addon.radiometry.offsets import OffsetSolver

WIDTH, HEIGHT = 64, 48


def _survey(a, b, seed=5, n_views=14, noise=0.05, own=0.0):
    """A flat site on a 90 x 40 grid flown by two lines of nadir views (the second turned round);
    each view reads the truth, plus a random offset (+-1.5), plus the fall-off a r^2 + b r^4 (and
    with `own` a fall-off of each shot's own, its a and b drawn with that deviation around 0),
    plus noise. Returns (positions, truth, samples, RadialSamples); survey.pixels: the samples'
    image positions, per view, of the last survey made."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(90.0), np.arange(40.0))
    positions = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    truth = rng.uniform(10, 20, len(positions))
    offsets = rng.uniform(-1.5, 1.5, n_views)
    half = n_views // 2
    samples, terms, _survey.pixels = [], [], []
    for k in range(n_views):
        line = k // half
        cx, cy = 20.0 + 50.0 * (k % half) / (half - 1), 14.0 + 12.0 * line
        sign = 1.0 if line == 0 else -1.0
        u, v = sign * (positions[:, 0] - cx) / 20.0, sign * (positions[:, 1] - cy) / 15.0
        idx = np.flatnonzero((np.abs(u) < 1) & (np.abs(v) < 1))
        xy = np.column_stack([(u[idx] + 1) / 2 * WIDTH, (v[idx] + 1) / 2 * HEIGHT])
        _survey.pixels.append(xy)
        t = radial_terms(xy, WIDTH, HEIGHT)
        coef = np.array([a, b]) + own * rng.normal(size=2)
        value = truth[idx] + offsets[k] + t @ coef + rng.normal(0, noise, idx.size)
        samples.append((idx, value.astype(np.float32), np.ones(idx.size, np.float32), np.ones(idx.size, np.float32)))
        terms.append(t)
    return positions, truth, samples, RadialSamples(terms, np.zeros(n_views, np.int64), ["camera"])


def test_radial_terms_and_image():
    t = radial_terms(np.array([[0.0, 0.0], [64.0, 48.0], [32.0, 24.0], [64.0, 24.0]]), WIDTH, HEIGHT)
    r2 = 32.0 ** 2 / (32.0 ** 2 + 24.0 ** 2)  # the middle of the right edge
    assert t.ravel().tolist() == pytest.approx([1, 1, 1, 1, 0, 0, r2, r2 * r2])
    image = flat_image([-0.3, -0.1], WIDTH, HEIGHT)
    assert image.shape == (HEIGHT, WIDTH)
    assert image[0, 0] == pytest.approx(-0.4, abs=0.02) and abs(image[HEIGHT // 2, WIDTH // 2]) < 1e-3


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_a_random_common_fall_off_is_recovered(seed):
    """Three random fall-offs (a, b each within +-0.5, the corner at least 0.15 from 0), 0.05 of
    noise: a and b within 0.02, the corner within 0.01; estimated, and the fused twin that of the
    same views without the fall-off (less the level, the offsets' median) where without the flat
    field it is not."""
    rng = np.random.default_rng(seed)
    while True:
        a, b = rng.uniform(-0.5, 0.5, 2)
        if abs(a + b) >= 0.15:
            break
    positions, truth, samples, radial = _survey(a, b, seed=seed)
    flat = fit_flat_field(samples, radial, OffsetSolver(samples, len(positions)))
    c = flat.cameras[0]
    assert c.estimated, c
    assert c.coefficients == pytest.approx((a, b), abs=0.02) and c.corner == pytest.approx(a + b, abs=0.01)
    done = harmonise_samples("offset", samples, positions, ("mean",), radial=radial)
    today = harmonise_samples("offset", samples, positions, ("mean",))  # no flat field: the bake before it
    _, _, clean, _ = _survey(0.0, 0.0, seed=seed)  # the same views (offsets, noise) without the fall-off
    reference = harmonise_samples("offset", clean, positions, ("mean",)).fusion.result("mean", 1).value
    errors = []
    for fusion in (done.fusion, today.fusion):
        d = fusion.result("mean", 1).value - reference
        d = d[np.isfinite(d)]
        errors.append(np.mean(np.abs(d - np.median(d))))  # less the level (the offsets' median)
    # here 0.0002 C against 0.041, 0.011 and 0.067 C (the three seeds)
    assert errors[0] < 0.002 and errors[1] > 20 * errors[0], (a, b, errors)


def test_a_subset_of_whole_texels_tells_the_same_field():
    """Beyond FIT_SAMPLES the field is fitted from a fixed subset of whole texels. This survey is
    small (15,789 samples; the real survey cuts 5.3 million to one): half of them give the corner
    within 0.02 C (here -0.388 against -0.395 from all) and a, b within 0.03 (a fifth: 0.05, the
    split of the corner between r^2 and r^4 is what fewer samples tell worst)."""
    positions, truth, samples, radial = _survey(-0.3, -0.1)
    total = sum(len(s[0]) for s in samples)
    cut = flat_field.survey_flat_field(samples, radial, len(positions), max_samples=total // 2).cameras[0]
    whole = flat_field.survey_flat_field(samples, radial, len(positions)).cameras[0]
    assert cut.estimated and cut.corner == pytest.approx(-0.4, abs=0.02), cut
    assert cut.coefficients == pytest.approx((-0.3, -0.1), abs=0.03), cut
    assert cut.coefficients != whole.coefficients  # a fit of other samples


def test_with_shading_the_field_is_taken_off_before_the_shots_own_shading():
    """harmonise = "shading" on the survey with a -0.4 C corner: the flat field is fitted with the
    offsets before the shading passes and kept (corner within 0.01 C), so the views' quadratic
    shadings take only what is left: their u^2 and v^2 terms within 0.05 of 0 (here 0.015; the
    fall-off is -0.26 u^2 - 0.14 v^2 in this frame, and without the flat field the shadings take
    it in, means -0.22 and -0.10, up to 0.25)."""
    from thermal_twin.thermal_addon.radiometry.shading import shading_basis

    positions, truth, samples, radial = _survey(-0.4, 0.0)
    bases = [shading_basis(xy, WIDTH, HEIGHT) for xy in _survey.pixels]
    done = harmonise_samples("shading", samples, positions, ("mean",), bases=bases, radial=radial)
    c = done.flat.cameras[0]
    assert c.estimated and c.corner == pytest.approx(-0.4, abs=0.01), c
    assert np.abs(done.shading[:, [2, 4]]).max() < 0.05, done.shading


def test_no_fall_off_is_left_out():
    positions, truth, samples, radial = _survey(0.0, 0.0)
    flat = fit_flat_field(samples, radial, OffsetSolver(samples, len(positions)))
    c = flat.cameras[0]
    assert not c.estimated and abs(c.corner) < 0.02 and c.gain < flat_field.MIN_GAIN, c
    done = harmonise_samples("offset", samples, positions, ("mean",), radial=radial)
    assert not done.flat.any_estimated and np.all(done.flat.coefficients(0) == 0)


def test_each_shots_own_fall_off_is_left_out():
    """Each view's a, b drawn around 0 (deviation 0.4): the views' differences show a radial field,
    but not one common to them: its corner is within 3 standard errors (across the views) of 0."""
    positions, truth, samples, radial = _survey(0.0, 0.0, own=0.4)
    c = fit_flat_field(samples, radial, OffsetSolver(samples, len(positions))).cameras[0]
    assert not c.estimated and "standard errors" in c.reason, c
    assert abs(c.shown) < flat_field.SELECT_T * c.standard_error


def test_two_cameras_get_a_field_each():
    """Every other view through a second camera with no fall-off: the first camera's -0.4 C corner
    is found, the second's is left out."""
    positions, truth, samples, radial = _survey(-0.4, 0.0)
    second = np.arange(len(samples)) % 2 == 1
    for k in np.flatnonzero(second):  # the second camera's views: their fall-off taken back off
        idx, value, w, cos = samples[k]
        samples[k] = (idx, (value - radial.terms[k] @ [-0.4, 0.0]).astype(np.float32), w, cos)
    radial = RadialSamples(radial.terms, second.astype(np.int64), ["first", "second"])
    first_c, second_c = fit_flat_field(samples, radial, OffsetSolver(samples, len(positions))).cameras
    assert first_c.estimated and first_c.corner == pytest.approx(-0.4, abs=0.02), first_c
    assert not second_c.estimated and abs(second_c.corner) < 0.02, second_c


FALL_OFF_C = 0.4  # the planted fall-off at the image corners


def _planted(folder, fall_off, seed=3):
    """The tiny survey's rendered views, each with a random offset (+-1.5 C), the radial fall-off
    (fall_off r^2, colder towards the corners) and 0.05 C of noise, as float EXRs."""
    rng = np.random.default_rng(seed)
    folder.mkdir()
    for k in range(8):
        image = cv2.imread(str(TINY / "thermal" / f"view_{k:02d}.exr"), cv2.IMREAD_UNCHANGED).astype(np.float64)
        image += rng.uniform(-1.5, 1.5) - flat_image([fall_off, 0.0], image.shape[1], image.shape[0])
        image += rng.normal(0.0, 0.05, image.shape)
        cv2.imwrite(str(folder / f"view_{k:02d}.exr"), image.astype(np.float32))
    return folder


def _survey_of(folder, images, harmonise="offset"):
    folder.mkdir(exist_ok=True)
    survey = tiny_survey_copy(folder, thermal=f'harmonise = "{harmonise}"\n')
    survey.write_text(survey.read_text().replace(f'images = "{(TINY / "thermal").as_posix()}"',
                                                 f'images = "{images.as_posix()}"'))
    return survey


def _spread(twin_folder, reference):
    """Mean absolute difference of a twin to the clean images' twin, less the median (the level)."""
    twin = outputs.read_exr(twin_folder / "temperature.exr")
    both = np.isfinite(twin) & np.isfinite(reference)
    d = twin[both] - reference[both]
    return float(np.mean(np.abs(d - np.median(d))))


@pytest.mark.blender
def test_the_tiny_surveys_fall_off_is_estimated_and_taken_off(tmp_path, capsys, monkeypatch):
    """The tiny survey's 8 views with a 0.4 C fall-off at the corners, random offsets and noise,
    harmonise = "offset": report.json says the flat field was estimated (corner -0.4 within
    0.01 C), the CLI line and report.html name it, and the twin is the clean images' twin to 0.02 C (measured
    0.014 C: the noise); with the field left out (the rule made to refuse it, as before it
    existed) 0.058 C. The same views without the fall-off: left out."""
    clean = tiny_survey_copy(tmp_path)
    assert run(capsys, "bake", clean, "--out", tmp_path / "clean", "--engine", "projection")[0] == 0
    reference = outputs.read_exr(tmp_path / "clean" / "temperature.exr")
    images = _planted(tmp_path / "planted", FALL_OFF_C)
    code, out, err = run(capsys, "bake", _survey_of(tmp_path / "with", images), "--out", tmp_path / "with" / "twin",
                         "--engine", "projection")
    assert code == 0, err
    report = json.loads((tmp_path / "with" / "twin" / "report.json").read_text())
    (camera,) = report["harmonisation"]["flat_field"]["cameras"]
    assert camera["estimated"] and camera["corner"] == pytest.approx(-FALL_OFF_C, abs=0.01), camera
    assert "flat field PINHOLE 160x128: estimated, corner -0.40" in out
    html = (tmp_path / "with" / "twin" / "report.html").read_text()
    assert "flat field (PINHOLE 160x128): estimated, corner -0.40" in html
    assert all(v["flat_field"] == pytest.approx(camera["coefficients"]) for v in report["views"]["used"])
    with_field = _spread(tmp_path / "with" / "twin", reference)
    monkeypatch.setattr(flat_field, "SELECT_T", float("inf"))  # every field left out: the bake before it
    code, out, err = run(capsys, "bake", _survey_of(tmp_path / "without", images), "--out",
                         tmp_path / "without" / "twin", "--engine", "projection")
    assert code == 0 and "flat field PINHOLE 160x128: left out" in out, err
    left_in = _spread(tmp_path / "without" / "twin", reference)
    assert with_field < 0.02 and left_in > 0.045, (with_field, left_in)  # here 0.014 against 0.058 C
    monkeypatch.undo()
    flat_images = _planted(tmp_path / "flat", 0.0)
    code, out, err = run(capsys, "bake", _survey_of(tmp_path / "none", flat_images), "--out",
                         tmp_path / "none" / "twin", "--engine", "projection")
    assert code == 0, err
    (camera,) = json.loads((tmp_path / "none" / "twin" / "report.json").read_text())["harmonisation"]["flat_field"][
        "cameras"]
    assert not camera["estimated"] and abs(camera["corner"]) < 0.01, camera
    assert _spread(tmp_path / "none" / "twin", reference) < 0.02


@pytest.mark.blender
def test_a_held_out_view_gets_the_others_flat_field(tmp_path, capsys, monkeypatch):
    """thermal validate on the planted survey: each held-out view's prediction adds the flat field
    the other views estimated (its corner -0.4 within 0.02 C), and the held-out view is predicted
    to the noise with its own offset removed (mean absolute error 0.044 and 0.046 C, the noise's
    0.040; with the field left out, as before it existed, 0.060 and 0.060 C)."""
    images = _planted(tmp_path / "planted", FALL_OFF_C)
    errors = {}
    for rule in ("data", "left out"):
        if rule == "left out":
            monkeypatch.setattr(flat_field, "SELECT_T", float("inf"))
        folder = tmp_path / rule.replace(" ", "_")
        code, out, err = run(capsys, "validate", _survey_of(folder, images), "--out", folder / "twin",
                             "--views", "2,5", "--engine", "projection")
        assert code == 0, err
        validation = json.loads((folder / "twin" / "validation.json").read_text())
        errors[rule] = [row["own_offset_removed"]["mean_abs"] for row in validation["per_view"]]
        for row in validation["per_view"]:
            if rule == "data":
                assert sum(row["flat_field"]) == pytest.approx(-FALL_OFF_C, abs=0.02), row
            else:
                assert "flat_field" not in row
    assert max(errors["data"]) < 0.05 and min(errors["left out"]) > 0.055, errors


def test_the_cli_line():
    summary = {"cameras": [{"camera": "A", "estimated": True, "coefficients": [-0.3, -0.1], "corner": -0.4,
                            "standard_error": 0.01, "gain": 0.4, "reason": ""},
                           {"camera": "B", "estimated": False, "coefficients": [0.01, 0.0], "corner": 0.01,
                            "standard_error": 0.02, "gain": 0.0, "reason": "why"}]}
    assert flat_field_line(summary) == ("flat field A: estimated, corner -0.400 +- 0.010 (a -0.300, b -0.100), "
                                        "40% off the views' differences; B: left out, corner +0.010 +- 0.020 "
                                        "(a +0.010, b +0.000): why")
    assert flat_field_line({}) == ""


def test_the_ortho_reads_a_view_with_its_flat_field_off(tmp_path):
    """thermal ortho fills from the views as the twin's fusion saw them: the view record's offset
    and flat field (report.json) taken off its decoded values."""
    from thermal_twin.thermal_addon.app.ortho_run import view_reader
    from thermal_twin.thermal_addon.app.survey_scene import view_values
    from thermal_twin.thermal_addon.bake.pairing import pair_views
    from thermal_twin.thermal_addon.io.colmap import read_model
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(tiny_survey_copy(tmp_path))
    views, _ = pair_views(survey, read_model(survey.colmap))
    coef = [-0.3, -0.1]
    report = {"views": {"used": [{"name": views[1].name, "offset": 0.5, "shading": [], "flat_field": coef}]}}
    got = view_reader(survey, views, report, frames=False)(1)
    camera = views[1].camera
    expected = view_values(survey, views[1], False) - 0.5 - flat_image(coef, camera.width, camera.height)
    assert np.nanmax(np.abs(got - expected)) < 1e-5
    assert np.nanmax(np.abs(got - view_values(survey, views[1], False) + 0.5)) > 0.35  # the corners: 0.4 C off
