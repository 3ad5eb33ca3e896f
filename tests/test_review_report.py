"""What a reviewer looks at: preview.png shows the twin's false colours and nothing else, and
report.html's charts and 3D view (the browser half is in test_report_browser.py)."""

import json

import numpy as np
import pytest
from conftest import tiny_survey_copy

pytestmark = [pytest.mark.blender, pytest.mark.slow]  # one bake of the tiny survey (about 25 s)


@pytest.fixture(scope="module")
def tiny_twin(tmp_path_factory, addon):
    import bpy

    from thermal_twin.thermal_addon.app.cli import main

    bpy.ops.wm.read_homefile(use_empty=True)
    tmp = tmp_path_factory.mktemp("review_twin")
    survey = tiny_survey_copy(tmp)
    assert main(["bake", str(survey), "--out", str(tmp / "out")]) == 0
    yield tmp / "out"
    bpy.ops.wm.read_homefile(use_empty=True)


def test_preview_shows_only_the_ramp_over_the_twin(tiny_twin):
    """Every pixel of the twin in preview.png (the render, left of the legend), away from the edges
    between surfaces (its 3x3 neighbourhood spans at most 12/255: a cube edge blends two colours),
    is within 2/255 of one of the colour map's 256 colours: the COLMAP sparse points (grey discs)
    and the anomaly markers are not in it. At least 90 % of the twin's pixels are tested."""
    import cv2

    from thermal_twin.thermal_addon import colormaps

    rgb = cv2.imread(str(tiny_twin / "preview.png"))[..., ::-1]
    render = np.ascontiguousarray(rgb[:, :800])  # preview_image renders 800 x 600, then adds the legend
    background = (render == 0).all(axis=-1)  # no world: black
    twin = cv2.erode((~background).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)  # not the silhouette
    k = np.ones((3, 3), np.uint8)
    spread = (cv2.dilate(render, k).astype(int) - cv2.erode(render, k).astype(int)).max(axis=-1)
    tested = twin & (spread <= 12)
    assert twin.sum() > 100_000 and tested.sum() >= 0.9 * twin.sum(), (twin.sum(), tested.sum())
    ramp = np.rint(colormaps.table(colormaps.DEFAULT) * 255)
    pixels = render[tested].astype(int)
    off_ramp = np.abs(pixels[:, None, :] - ramp[None]).max(axis=-1).min(axis=-1)
    assert off_ramp.max() <= 2, (int(off_ramp.max()), int((off_ramp > 2).sum()))
    report = json.loads((tiny_twin / "report.json").read_text())
    assert report["views"]["used"]  # a real twin, baked from the views
