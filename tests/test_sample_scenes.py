"""The sample surveys: deterministic generators, pixels that match the truth, truth statistics
that match an independent integration of T over the mesh."""

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
import trimesh
from conftest import ROOT
from same_files import FLOAT32_REL, array_differences, assert_same_outputs, colmap_differences, text_differences

from sample_scenes import kit
from sample_scenes.facade import generate as facade

FACADE = ROOT / "sample_scenes" / "facade"


def _run(module, *args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env, check=True, timeout=900)


def test_plate_generator_is_deterministic_and_matches_the_committed_files(tmp_path):
    """The plate's committed files (all but the frame stacks) against a regeneration, by tolerance."""
    _run("sample_scenes.plate.generate", "--out", str(tmp_path / "a"), "--no-frames")
    _run("sample_scenes.plate.generate", "--out", str(tmp_path / "b"), "--no-frames")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) > 10
    for rel in files:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    assert_same_outputs(ROOT / "sample_scenes" / "plate", tmp_path / "a", files)


def test_tiny_generator_is_deterministic_and_matches_the_committed_files(tmp_path):
    """Two runs here give the same bytes; the committed files (made on another CPU) agree with a
    regeneration to the stated tolerances (same_files.py: doubles to 1e-9, float32 images to 1e-6,
    integer images exactly), never byte for byte."""
    _run("sample_scenes.tiny.generate", "--out", str(tmp_path / "a"))
    _run("sample_scenes.tiny.generate", "--out", str(tmp_path / "b"))
    committed = ROOT / "sample_scenes" / "tiny"
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) > 40
    for rel in files:
        same = (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes()
        assert same, f"{rel} differs between two runs"
    assert_same_outputs(committed, tmp_path / "a", files)


def test_facade_generator_reproduces_committed_views(tmp_path):
    """Static files and three thermal views (one with reflections) regenerated: the 16-bit counts
    and masks exactly, doubles (poses, points, truth statistics) to 1e-9 relative, the float32
    truth texture to 1e-6."""
    _run("sample_scenes.facade.generate", "--out", str(tmp_path), "--views", "0,10,41")
    names = ["mesh.obj", "mesh_no_uv.ply", "probes.csv", "truth.json", "survey.toml", "truth_interior.png",
             "truth_component.png", "truth_temperature.exr", "thermal/IMG_0000_T.png", "thermal/IMG_0010_T.png",
             "thermal/IMG_0041_T.png"]
    names += [f"colmap/sparse/0/{n}" for n in ("cameras.bin", "images.bin", "points3D.bin", "frames.bin", "rigs.bin")]
    assert_same_outputs(FACADE, tmp_path, names)


def test_the_comparison_catches_what_matters(tmp_path):
    """same_files passes last-bit differences and fails real ones: a pose off by 1e-6, a count off
    by one, a statistic off in its 8th digit, NaN moved."""
    import pycolmap

    committed = ROOT / "sample_scenes" / "tiny" / "pinhole" / "colmap" / "sparse" / "0"
    model = pycolmap.Reconstruction(str(committed))
    image = model.images[next(iter(model.images))]
    for shift, ok in ((1e-12, True), (1e-6, False)):
        moved = pycolmap.Reconstruction(str(committed))
        frame = moved.frames[moved.images[image.image_id].frame_id]
        rig_from_world = frame.rig_from_world
        rig_from_world.translation = rig_from_world.translation + np.array([shift, 0.0, 0.0])
        frame.rig_from_world = rig_from_world
        out = tmp_path / f"moved_{shift}"
        out.mkdir()
        moved.write(str(out))
        assert (not colmap_differences(committed, out)) is ok, shift
    assert not text_differences('{"mean_c": 12.300000000000001}', '{"mean_c": 12.3}')
    assert text_differences('{"mean_c": 12.3000001}', '{"mean_c": 12.3}')
    assert text_differences('{"kind": "warm"}', '{"kind": "cold"}')
    counts = np.arange(12, dtype=np.uint16).reshape(3, 4)
    assert array_differences(counts, counts + (np.arange(12).reshape(3, 4) == 5), 0.0)
    floats = np.array([1.0, np.nan, 3.0], np.float32)
    assert not array_differences(floats, np.nextafter(floats, np.float32(10)), FLOAT32_REL)
    assert array_differences(floats, np.array([1.0, 2.0, np.nan], np.float32), FLOAT32_REL)


def test_facade_pixels_match_the_truth_at_the_ray_hit():
    """Noise-free pixels re-checked: one ray per pixel centre into the mesh, T at the hit.

    The image averages 2x2 rays per pixel, so a pixel whose four sub-rays all land on the same
    smooth part of one component equals T at the centre hit up to the field's curvature."""
    charts = facade.charts()
    kit.pack_atlas(charts, 8, facade.TEXTURE)
    renderer = kit.Renderer(charts, facade.temperature, facade.SKY_C)
    poses = facade.rgb_poses()
    cam = facade.THERMAL_CAMERA
    rng = np.random.default_rng(0)
    for view in (5, 20):
        raw = cv2.imread(str(FACADE / "thermal_clean" / f"IMG_{view:04d}_T.png"), cv2.IMREAD_UNCHANGED)
        image = raw.astype(np.float64) * facade.SLOPE + facade.INTERCEPT
        pose = facade.THERMAL_FROM_RGB @ poses[view][1]
        world_from_cam = pose.inverse()
        xy = np.column_stack([rng.integers(0, cam.width, 3000), rng.integers(0, cam.height, 3000)]).astype(float)
        offsets = np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75], [0.5, 0.5]])
        comps, values = [], []
        for off in offsets:
            dirs = cam.ray_from_img(xy + off) @ world_from_cam.rotation.T
            hit, loc, face = renderer.cast(np.repeat(world_from_cam.translation[None], len(xy), 0), dirs)
            comp = np.where(hit, renderer.face_component[np.maximum(face, 0)], "sky")
            comps.append(comp)
            values.append(np.where(hit, facade.temperature(np.nan_to_num(loc), comp), facade.SKY_C))
        same = np.all([c == comps[0] for c in comps], axis=0)
        centre_value = values[-1]
        got = image[xy[:, 1].astype(int), xy[:, 0].astype(int)]
        expected = np.mean(values[:4], axis=0)
        assert same.sum() > 1500
        # the image is the 2x2 average, quantised to 0.01 C counts
        assert np.max(np.abs(got[same] - expected[same])) <= 0.0051
        assert np.median(np.abs(got[same] - centre_value[same])) < 0.01


def test_truth_statistics_agree_with_monte_carlo_integration():
    truth = json.loads((FACADE / "truth.json").read_text())
    charts = facade.charts()
    rng = np.random.default_rng(42)
    points, components = kit.surface_samples(charts, 4000.0, rng)  # uniform in area
    t = facade.temperature(points, components)
    for name, stats in truth["components"].items():
        v = t[components == name]
        assert v.size > 1000
        assert np.mean(v) == pytest.approx(stats["mean_c"], abs=0.02), name
        assert np.percentile(v, 95) == pytest.approx(stats["p95_c"], abs=0.05), name
        assert v.min() >= stats["min_c"] - 0.05 and v.max() <= stats["max_c"] + 0.05, name


def _read_obj(path):
    """Vertices, UVs, faces (vertex and UV indices) and the group of each face of our OBJ."""
    v, vt, fv, ft, groups, current = [], [], [], [], [], None
    for line in path.read_text().splitlines():
        head, _, rest = line.partition(" ")
        if head == "v":
            v.append([float(x) for x in rest.split()])
        elif head == "vt":
            vt.append([float(x) for x in rest.split()])
        elif head == "g":
            current = rest.strip()
        elif head == "f":
            pairs = [c.split("/") for c in rest.split()]
            fv.append([int(a) - 1 for a, _ in pairs])
            ft.append([int(b) - 1 for _, b in pairs])
            groups.append(current)
    return np.array(v), np.array(vt), np.array(fv), np.array(ft), np.array(groups)


def test_truth_texture_matches_the_analytic_field():
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    tex = cv2.imread(str(FACADE / "truth_temperature.exr"), cv2.IMREAD_UNCHANGED)[::-1]  # Blender rows
    vertices, uvs, faces, face_uvs, groups = _read_obj(FACADE / "mesh.obj")
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pts, face = trimesh.sample.sample_surface(mesh, 4000, seed=3)
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face], pts)
    uv = np.einsum("ij,ijk->ik", bary, uvs[face_uvs[face]])
    res = tex.shape[0]
    col = np.clip((uv[:, 0] * res).astype(int), 0, res - 1)
    row = np.clip((uv[:, 1] * res).astype(int), 0, res - 1)
    texel_value = tex[row, col]
    ok = np.isfinite(texel_value)
    assert ok.mean() > 0.97  # samples on a chart's last half texel may fall outside the texel grid
    direct = facade.temperature(pts, groups[face])
    # a texel holds T at its centre, up to 0.6 cm away: the wall gradients allow a few 0.01 C
    assert np.median(np.abs(texel_value[ok] - direct[ok])) < 0.01
    assert np.percentile(np.abs(texel_value[ok] - direct[ok]), 99) < 0.2
