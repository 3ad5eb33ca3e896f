"""Harmonisation on frames without EXIF (the tiny survey's float EXRs): each view the bake holds is
estimated without capture times, and capture times from a CSV ([thermal] capture_times) predict
held-out views. The truth is planted: each view's image is the clean render plus a known offset
(and a known shading, a quadratic across its frame)."""

import json

import cv2
import numpy as np
import pytest
from conftest import TINY, run, tiny_survey_copy

from thermal_twin.thermal_addon.io import outputs
from thermal_twin.thermal_addon.radiometry.shading import shading_image

N_VIEWS = 8
SECONDS = 10.0 * np.arange(N_VIEWS) + 3.0  # view_00 .. view_07, 10 s apart


def _planted(folder, offsets, shading=None):
    """The tiny survey's images with each view's offset (and shading) added, as float EXRs."""
    folder.mkdir()
    for k in range(N_VIEWS):
        image = cv2.imread(str(TINY / "thermal" / f"view_{k:02d}.exr"), cv2.IMREAD_UNCHANGED).astype(np.float64)
        image += offsets[k]
        if shading is not None:
            image += shading_image(shading[k], image.shape[1], image.shape[0])
        cv2.imwrite(str(folder / f"view_{k:02d}.exr"), image.astype(np.float32))
    return folder


def _survey(folder, images, thermal=""):
    survey = tiny_survey_copy(folder, thermal=thermal)
    survey.write_text(survey.read_text().replace(f'images = "{(TINY / "thermal").as_posix()}"',
                                                 f'images = "{images.as_posix()}"'))
    return survey


def _views(report):
    return {v["name"]: v for v in report["views"]["used"]}


@pytest.mark.blender
def test_the_views_in_the_bake_are_estimated_without_capture_times(tmp_path, capsys):
    """harmonise = "shading" on EXRs (no EXIF, no CSV): check warns (it does not refuse), the bake
    estimates every view's offset (the planted ones less their median, the survey's level, within
    0.05 C) and shading, and the twin is the clean twin's to 0.1 C (the planted views' twin alone:
    0.31 C)."""
    rng = np.random.default_rng(7)
    offsets = rng.uniform(-1.5, 1.5, N_VIEWS)
    shading = rng.normal(0.0, 0.3, (N_VIEWS, 5))
    images = _planted(tmp_path / "planted", offsets, shading)
    clean = tiny_survey_copy(tmp_path)
    assert run(capsys, "bake", clean, "--out", tmp_path / "clean", "--engine", "projection")[0] == 0
    twins = {}
    for mode in ("none", "shading"):
        (tmp_path / mode).mkdir()
        survey = _survey(tmp_path / mode, images, f'harmonise = "{mode}"\n')
        if mode == "shading":
            code, out, err = run(capsys, "check", survey)
            assert code == 0 and "needs each thermal image's capture time" in err and "a bake estimates" in err
        code, _, err = run(capsys, "bake", survey, "--out", tmp_path / mode / "twin", "--engine", "projection")
        assert code == 0, err
        twins[mode] = tmp_path / mode / "twin"
    report = json.loads((twins["shading"] / "report.json").read_text())
    views = _views(report)
    estimated = np.array([views[f"view_{k:02d}"]["offset"] for k in range(N_VIEWS)])
    truth = offsets - np.median(offsets)  # the offsets' median is the survey's level (harmonise.py)
    assert np.max(np.abs(estimated - truth)) < 0.05, (estimated, truth)  # here 0.030 C
    assert all(len(views[f"view_{k:02d}"]["shading"]) == 5 for k in range(N_VIEWS))
    reference = outputs.read_exr(tmp_path / "clean" / "temperature.exr")
    spread = {}
    for mode, folder in twins.items():
        twin = outputs.read_exr(folder / "temperature.exr")
        both = np.isfinite(twin) & np.isfinite(reference)
        d = twin[both] - reference[both]
        spread[mode] = float(np.mean(np.abs(d - np.median(d))))  # less the survey's level
    assert spread["none"] > 0.25 and spread["shading"] < 0.1, spread  # here 0.31 and 0.063 C


@pytest.mark.blender
def test_capture_times_from_a_csv_predict_the_held_out_views(tmp_path, capsys):
    """Offsets drifting linearly in capture time, the times in a CSV: thermal validate predicts each
    held-out view's offset from its neighbours' at its time (the planted offset, on the level of
    the views in its bake, within 0.03 C). Without the CSV validate refuses before its bake."""
    offsets = 0.05 * SECONDS - 1.0
    images = _planted(tmp_path / "planted", offsets)
    survey = _survey(tmp_path, images, 'harmonise = "smooth"\n')
    code, _, err = run(capsys, "validate", survey, "--out", tmp_path / "refused", "--views", "3,5",
                       "--engine", "projection")
    assert code == 2 and "needs each thermal image's capture time" in err and "capture_times" in err
    assert "bake views" not in err and not (tmp_path / "refused").exists()  # before the bake
    times = tmp_path / "times.csv"
    # any origin, any order, file names or stems, a header: only the differences count
    rows = [f"view_{k:02d}{'.exr' if k % 2 else ''},{SECONDS[k] + 1000.0}" for k in range(N_VIEWS)]
    times.write_text("image,seconds\n" + "\n".join(reversed(rows)) + "\n")
    survey.write_text(survey.read_text().replace('harmonise = "smooth"\n',
                                                 'harmonise = "smooth"\ncapture_times = "times.csv"\n'))
    code, _, err = run(capsys, "check", survey)
    assert code == 0 and "capture time" not in err
    code, _, err = run(capsys, "validate", survey, "--out", tmp_path / "twin", "--views", "3,5",
                       "--engine", "projection")
    assert code == 0, err
    validation = json.loads((tmp_path / "twin" / "validation.json").read_text())
    for row in validation["per_view"]:
        k = int(row["view"][-2:])
        others = np.delete(offsets, k)
        truth = offsets[k] - np.median(others)  # the held-out twin's level: its views' median offset
        assert row["predicted_offset"] == pytest.approx(truth, abs=0.03), (row["view"], row["predicted_offset"], truth)


@pytest.mark.parametrize("csv_text, said", [
    ("image,seconds\nview_00,0\nview_01,abc\n", "line 3: the capture time of 'view_01' must be a number"),
    ("view_00,0\nview_00.exr,1\n", "line 2: 'view_00.exr' is in the file twice"),
    ("image,seconds\nview_00,0\nview_01,3\n",
     "[thermal] capture_times has no row for 6 of the 8 thermal images: view_02"),
])
def test_a_wrong_capture_times_csv_is_named(tmp_path, capsys, csv_text, said):
    (tmp_path / "times.csv").write_text(csv_text)
    survey = tiny_survey_copy(tmp_path, thermal='harmonise = "shading"\ncapture_times = "times.csv"\n')
    code, _, err = run(capsys, "check", survey)
    assert code == 2 and f"{tmp_path / 'times.csv'}: {said}" in err, err
