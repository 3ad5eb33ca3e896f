"""`thermal reconstruct`: pycolmap SfM on real thermal images, checked against the survey's own
COLMAP model (camera centres after a similarity), and the terrain mesh."""

import json
import shutil

import numpy as np
from conftest import dataset

from thermal_twin.thermal_addon.app.cli import main


def _umeyama(src, dst):
    """Similarity (s, R, t) with dst ~ s R src + t (least squares)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, d, vt = np.linalg.svd(b.T @ a / len(src))
    sign = np.eye(3)
    sign[2, 2] = np.sign(np.linalg.det(u @ vt))
    r = u @ sign @ vt
    s = np.trace(np.diag(d) @ sign) / (a**2).sum(1).mean()
    return s, r, md - s * r @ ms


def test_reconstruct_a_flight_line_of_the_real_survey(tmp_path, capsys):
    import pycolmap

    images = sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[:12]
    folder = tmp_path / "images"
    folder.mkdir()
    for p in images:
        shutil.copy(p, folder / p.name)
    code = main(["reconstruct", str(folder), "--out", str(tmp_path / "out"), "--matcher", "sequential", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["registered"] >= 10 and summary["points"] > 500
    assert summary["mean_reprojection_error_px"] < 1.5
    ours = pycolmap.Reconstruction(str(tmp_path / "out" / "sparse" / "0"))
    names = [im.name for im in ours.images.values()
             if im.name.rsplit(".", 1)[0] in _reference_centres()]  # the reference names them .png
    assert len(names) >= 10
    _assert_centres_match(ours, names)
    terrain = (tmp_path / "out" / "terrain.obj").read_text()
    assert terrain.count("\nf ") > 100 and "vt " in terrain
    assert not (tmp_path / "out" / ".sfm").exists()


def _reference_centres() -> dict:
    """{image stem: camera centre} of the shared survey's careful model."""
    import pycolmap

    ref = pycolmap.Reconstruction(str(dataset("dji_m2ea_nadir", "colmap_sparse")))
    return {im.name.rsplit(".", 1)[0]: im.projection_center() for im in ref.images.values()}


def _assert_centres_match(ours, names):
    """Our model's camera centres on the reference's within 2 % of its extent, after a similarity."""
    ref_centres = _reference_centres()
    src = np.array([ours.find_image_with_name(n).projection_center() for n in names])
    dst = np.array([ref_centres[n.rsplit(".", 1)[0]] for n in names])
    s, r, t = _umeyama(src, dst)
    residual = np.linalg.norm((s * src @ r.T + t) - dst, axis=1)
    extent = np.linalg.norm(dst - dst.mean(0), axis=1).max()
    assert np.sqrt(np.mean(residual**2)) < 0.02 * extent


def test_reconstruct_refuses_too_few_images(tmp_path):
    (tmp_path / "one").mkdir()
    shutil.copy(sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[0], tmp_path / "one")
    assert main(["reconstruct", str(tmp_path / "one"), "--out", str(tmp_path / "out")]) == 2
    assert main(["reconstruct", str(tmp_path / "missing"), "--out", str(tmp_path / "out")]) == 2


def test_init_on_float_exr_and_npy_frames_registers_them(tmp_path, capsys):
    """Float frames in degrees C, half EXR and half NPY, made from 12 of the real survey's R-JPEGs:
    init reconstructs them from their decoded values (it once failed: "no model could be
    reconstructed"), the model names the files themselves, and its cameras sit where the survey's
    own COLMAP model puts them. The values are an increasing function of the raw counts, as DJI's
    degrees C are, so the features see what they would see in degrees C."""
    import cv2
    import pycolmap

    from thermal_twin.thermal_addon.io.rjpeg import read_dji_raw

    folder = tmp_path / "floats"
    folder.mkdir()
    for k, p in enumerate(sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[:12]):
        celsius = (read_dji_raw(p).astype(np.float32) * 0.04 - 273.15).astype(np.float32)
        celsius[:2, :2] = np.nan  # no-data pixels do not stop a frame
        if k % 2:
            np.save(folder / f"{p.stem}.npy", celsius)
        else:
            assert cv2.imwrite(str(folder / f"{p.stem}.exr"), celsius)
    assert main(["init", str(folder), "--out", str(tmp_path / "survey"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ok"] and summary["reconstruction"]["pictures"] == "decoded values, histogram-equalised"
    ours = pycolmap.Reconstruction(str(tmp_path / "survey" / "reconstruction" / "sparse" / "0"))
    names = sorted(im.name for im in ours.images.values())
    assert len(names) >= 10 and all(n.endswith((".exr", ".npy")) for n in names)
    _assert_centres_match(ours, names)
    assert main(["check", str(tmp_path / "survey" / "survey.toml")]) == 0
