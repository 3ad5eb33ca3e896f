"""`thermal init` on RGB + thermal pairs (the facade shot by a dual-sensor drone, known rig): it
reconstructs from the RGB images, finds the thermal camera and the rig from the pairs, and the
twin baked through them meets the facade's accuracy."""

import json
import os
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from conftest import ROOT

from sample_scenes import kit
from sample_scenes.facade_pairs import generate as pairs
from sample_scenes.reference import texel_truth
from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.geo.georeference import umeyama
from thermal_twin.thermal_addon.io.colmap import read_model

# Left to `make test-all` (rendering 84 images and two structures from motion: 270 s before any
# assertion). `make test` covers the parts: tests/test_rig_pairs.py the hand-eye solve and the rig
# bundle adjustment on the facade's own rig and tracks, tests/test_reconstruct.py the structure from
# motion (real flight; float frames), tests/test_init.py the inventory finding the _W twins,
# tests/test_survey.py the pairing by stem_replace, and
# tests/test_bake_facade.py the accuracy bounds of the projection bake on the facade.
pytestmark = [pytest.mark.slow, pytest.mark.blender]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _run(*args, timeout=1200):
    run = subprocess.run([sys.executable, *args], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, run.stderr[-3000:]
    return run


@pytest.fixture(scope="module")
def initialised(tmp_path_factory):
    root = tmp_path_factory.mktemp("pairs")
    views = range(len(pairs.facade.rgb_poses()))
    jobs = [subprocess.Popen([sys.executable, "-m", "sample_scenes.facade_pairs.generate", "--out", str(root),
                              "--views", ",".join(str(v) for v in views if v % 2 == half)], cwd=ROOT, env=ENV)
            for half in (0, 1)]  # the two cores render half the views each
    assert [job.wait(timeout=900) for job in jobs] == [0, 0]
    out = root / "survey"
    summary = json.loads(_run("-m", "thermal_addon", "init", str(root / "images"), "--out", str(out), "--json").stdout)
    return root, out, summary


def _sfm_from_truth(out):
    """The similarity from the truth's frame into the reconstruction's (SfM fixes neither)."""
    model = read_model(out / "reconstruction" / "sparse" / "0")
    truth = dict(pairs.facade.rgb_poses())
    images = list(model.images.values())
    return umeyama(np.array([truth[im.name.removesuffix("_W.JPG")].centre for im in images]),
                   np.array([im.cam_from_world.centre for im in images]))


def test_init_reconstructs_from_the_rgb_images_and_recovers_the_rig(initialised):
    root, out, summary = initialised
    assert summary["ok"], summary["problems"]
    assert not summary["warnings"], summary["warnings"]  # the RGB images beside the thermal ones are not "unposed"
    survey = tomllib.loads((out / "survey.toml").read_text())
    assert survey["thermal"]["pairing"] == "stem" and survey["thermal"]["stem_replace"] == ["_W", "_T"]
    model = read_model(out / "reconstruction" / "sparse" / "0")
    assert len(model.images) == 42 and all(im.name.endswith("_W.JPG") for im in model.images.values())
    rig = Rigid3.from_quaternion(survey["thermal"]["rig"]["rotation_wxyz"], survey["thermal"]["rig"]["translation"])
    to_sfm = _sfm_from_truth(out)
    offset_m = rig.translation / to_sfm.scale  # the rig's offset is in reconstruction units
    truth = pairs.THERMAL_FROM_RGB
    assert np.linalg.norm(offset_m - truth.translation) < 0.01
    angle = np.degrees(np.arccos(np.clip((np.trace(rig.rotation.T @ truth.rotation) - 1) / 2, -1, 1)))
    assert angle < 0.2
    camera = survey["thermal"]["camera"]
    assert camera["model"] == "OPENCV" and (camera["width"], camera["height"]) == (640, 512)
    fx, fy, cx, cy = camera["params"][:4]
    true = pairs.THERMAL_CAMERA.params
    assert fx == pytest.approx(true[0], rel=0.005) and fy == pytest.approx(true[1], rel=0.005)
    assert abs(cx - true[2]) < 3.0 and abs(cy - true[3]) < 3.0
    assert "rig bundle adjustment" in (out / "survey.toml").read_text()  # the survey says how it was found


def test_the_twin_through_the_recovered_rig_meets_the_facades_accuracy(initialised):
    """The facade's own mesh placed in the reconstruction's frame (as a mesh made from the same
    RGB images would be), the known radiometric line, the median bake: the noisy facade's bounds
    (tests/test_bake_facade.py)."""
    import cv2

    root, out, _ = initialised
    to_sfm = _sfm_from_truth(out)
    charts = pairs.charts()
    kit.pack_atlas(charts, 4, pairs.TEXTURE)  # texel_truth's atlas for this scene
    for c in charts:
        c.origin = to_sfm.apply(c.origin[None])[0]
        c.edge_s, c.edge_t = (to_sfm.scale * to_sfm.rotation @ e for e in (c.edge_s, c.edge_t))
    kit.write_obj(out / "facade.obj", charts)
    text = re.sub(r"(?m)^mesh = .*$", 'mesh = "facade.obj"', (out / "survey.toml").read_text())
    text = text.replace("\n[bake]", f"\n[radiometry]\nslope = {pairs.facade.SLOPE!r}\n"
                                    f"intercept = {pairs.facade.INTERCEPT!r}\n\n[bake]")
    (out / "survey_facade.toml").write_text(text)
    twin = out / "twin"
    _run("-m", "thermal_addon", "bake", str(out / "survey_facade.toml"), "--out", str(twin), "--resolution",
         str(pairs.TEXTURE), "--engine", "projection")
    truth = texel_truth(pairs, pairs.TEXTURE)
    t = cv2.imread(str(twin / "temperature.exr"), cv2.IMREAD_UNCHANGED)[::-1]  # files are top-down
    views = cv2.imread(str(twin / "views.exr"), cv2.IMREAD_UNCHANGED)[::-1]
    t, views = (a[..., 0] if a.ndim == 3 else a for a in (t, views))
    err = t - truth["truth"]
    seen = np.isfinite(t) & truth["on"]
    interior = seen & truth["interior"] & (views >= 3)
    assert interior.sum() > 300000
    assert np.sqrt(np.mean(err[interior] ** 2)) <= 0.04
    assert np.percentile(np.abs(err[interior]), 99) <= 0.15
    assert np.sqrt(np.mean(err[seen] ** 2)) <= 0.15
