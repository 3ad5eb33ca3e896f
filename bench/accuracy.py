"""Accuracy against independent truth, printed as figures (the tests assert the thresholds).

    .venv/bin/python bench/accuracy.py [--resolution 1024]

- castle (real COLMAP model): reprojection through the imported Blender cameras vs pycolmap;
- tiny: share of texels whose pixel-ID bake equals the independent reference exactly;
- facade: RMSE / p99 against the analytic truth per fusion mode, noisy and noise-free,
  and the error left in the reflection blobs.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)


def castle():
    import pycolmap
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from thermal_twin.thermal_addon.scene.camera_objects import activate_camera
    from thermal_twin.thermal_addon.scene.colmap_import import import_colmap

    sys.path.insert(0, str(ROOT / "tools"))
    from datasets import data_root  # make datasets

    path = data_root() / "colmap_sceaux_castle" / "bin"
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    result = import_colmap(path)
    ref = pycolmap.Reconstruction(str(path))
    scene = bpy.context.scene
    worst, n = 0.0, 0
    for obj in result.cameras:
        image = ref.images[obj.data.thermal.image_id]
        xyz = np.array([ref.points3D[p.point3D_id].xyz for p in image.points2D if p.has_point3D()])
        activate_camera(scene, obj)
        cam = obj.data.thermal.to_camera()
        ndc = np.array([tuple(world_to_camera_view(scene, obj, Vector(p))) for p in xyz])
        w, h = scene.render.resolution_x, scene.render.resolution_y
        (fx, fy), (cx, cy) = cam.focal, cam.principal_point
        norm = np.column_stack([(ndc[:, 0] * w - cx) / fx, ((1 - ndc[:, 1]) * h - cy) / fy])
        ours = cam.img_from_normalized(norm)
        pose = image.cam_from_world()
        theirs = np.array(ref.cameras[image.camera_id].img_from_cam(xyz @ pose.rotation.matrix().T + pose.translation))
        worst = max(worst, float(np.abs(ours - theirs).max()))
        n += len(xyz)
    print(f"castle: {n} observations through 11 Blender cameras, max |ours - pycolmap| = {worst:.5f} px")


def tiny_pixel_id():
    import bpy

    from sample_scenes.reference import reference_view, texel_truth
    from sample_scenes.tiny import generate as tiny
    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    for variant in ("pinhole", "fisheye"):
        survey = load_survey(ROOT / "sample_scenes" / "tiny" / variant / "survey_pixel_id.toml")
        bpy.ops.wm.read_homefile(use_empty=True)
        per_view = {}

        def keep(view, seen, idx, value, weight, cos, store=per_view):
            store[view.name] = (idx, value)

        sd = survey_scene.build_scene(survey, progress=None)
        result = bake_run.bake_survey(sd, on_view=keep)
        ref = texel_truth(tiny, survey.bake.resolution)
        exact = total = 0
        for view, _ in sd.views:
            idx, val = per_view[view.name]
            ref_seen, px = reference_view(ref, view, survey.bake.max_incidence_deg)
            texels = result.covered[idx]
            both = ref_seen[texels]
            expected = np.floor(px[texels[both], 1]) * view.camera.width + np.floor(px[texels[both], 0])
            exact += int((np.rint(val[both]) == expected).sum())
            total += int(both.sum())
        print(f"tiny {variant}: pixel-ID bake exact for {exact / total:.4%} of {total} seen texel samples")


def facade(resolution):
    import bpy

    from sample_scenes.facade import generate as fg
    from sample_scenes.reference import texel_truth
    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    truth = texel_truth(fg, resolution)
    region = np.zeros(truth["on"].shape, bool)
    pts = np.nan_to_num(truth["points"])
    for blobs in fg.REFLECTION_VIEWS.values():
        for centre, _, sigma in blobs:
            region |= np.linalg.norm(pts - np.array(centre), axis=2) < 2 * sigma
    region &= truth["interior"]
    for label, survey_file in (("noise-free", "survey_clean.toml"), ("noisy", "survey_known_line.toml")):
        survey = load_survey(ROOT / "sample_scenes" / "facade" / survey_file).with_bake(resolution=resolution)
        bpy.ops.wm.read_homefile(use_empty=True)
        result = bake_run.bake_survey(survey_scene.build_scene(survey, progress=None))
        print(f"facade {label}, {resolution}^2:  mode      RMSE int>=3  p99 int>=3  RMSE all seen  "
              "max err in reflections")
        for mode in ("mean", "weighted", "median", "min", "max"):
            fused = result.fusion.result(mode)
            t = result.texture(fused.value * fg.SLOPE + fg.INTERCEPT)
            views = result.texture(fused.count.astype(np.float32), 0.0)
            err = t - truth["truth"]
            seen = np.isfinite(t) & truth["on"]
            inner = seen & truth["interior"] & (views >= 3)
            rmse_inner = np.sqrt(np.mean(err[inner] ** 2))
            p99 = np.percentile(np.abs(err[inner]), 99)
            print(f"{'':32s}{mode:9s} {rmse_inner:8.4f} C  {p99:8.3f} C  {np.sqrt(np.mean(err[seen] ** 2)):10.4f} C  "
                  f"{np.abs(err[seen & region]).max():12.3f} C")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--resolution", type=int, default=1024)
    args = parser.parse_args()
    from thermal_twin.thermal_addon.scene.registration import ensure_registered

    ensure_registered()
    castle()
    tiny_pixel_id()
    facade(args.resolution)


if __name__ == "__main__":
    main()
