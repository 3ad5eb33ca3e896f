"""Import speed and memory: a 1,000-image, 200,000-point model made with pycolmap.synthesize_dataset.

Prints, each stage in its own process (so peak RSS is the stage's own): pycolmap's read (the
baseline), our read into dataclasses, and the full Blender import (cameras + point cloud), with
the ratios to pycolmap's read. Aim: Blender import <= 10x pycolmap's read.

    .venv/bin/python bench/import_colmap.py [--images 1000] [--points 200000]
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

STAGE = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)
path, stage = {path!r}, {stage!r}
t = time.perf_counter()
if stage == "pycolmap":
    import pycolmap
    t = time.perf_counter()
    rec = pycolmap.Reconstruction(path)
    n = rec.num_points3D()
elif stage == "library":
    from thermal_twin.thermal_addon.io.colmap import read_model
    t = time.perf_counter()
    n = len(read_model(path).points)
else:
    import bpy
    from thermal_twin.thermal_addon.scene import registration
    registration.ensure_registered()
    from thermal_twin.thermal_addon.scene.colmap_import import import_colmap
    bpy.ops.wm.read_homefile(use_empty=True)
    t = time.perf_counter()
    n = len(import_colmap(path).cameras)
seconds = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({{"seconds": seconds, "peak_rss_mb": peak, "n": n}}))
"""


def run_stage(path, stage):
    code = STAGE.format(root=str(ROOT), path=str(path), stage=stage)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--images", type=int, default=1000)
    parser.add_argument("--points", type=int, default=200000)
    args = parser.parse_args()
    import pycolmap

    with tempfile.TemporaryDirectory() as tmp:
        options = pycolmap.SyntheticDatasetOptions()
        options.num_rigs, options.num_cameras_per_rig, options.num_frames_per_rig = 1, 1, args.images
        options.num_points3D = args.points
        options.track_length = 8  # a realistic mean track length (the default tracks every point in every image)
        rec = pycolmap.synthesize_dataset(options)
        rec.write_binary(tmp)
        print(f"model: {rec.num_reg_images()} images, {rec.num_points3D()} points, "
              f"{rec.compute_num_observations()} observations")
        results = {stage: run_stage(tmp, stage) for stage in ("pycolmap", "library", "blender")}
    base = results["pycolmap"]["seconds"]
    print(f"{'stage':<28}{'seconds':>10}{'x pycolmap':>12}{'peak RSS MB':>14}")
    for stage, label in (("pycolmap", "pycolmap read (baseline)"), ("library", "thermal_addon.read_model"),
                         ("blender", "Blender import (cameras+points)")):
        r = results[stage]
        print(f"{label:<28}{r['seconds']:>10.2f}{r['seconds'] / base:>12.1f}{r['peak_rss_mb']:>14.0f}")


if __name__ == "__main__":
    main()
