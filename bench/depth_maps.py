"""A view's depth map by triangles (edge_weights.PixelGrid, kernels.depth_raster) against embree's
rays, on terrains of growing size: what sets edge_weights.RASTER_TRIANGLES.

    .venv/bin/python bench/depth_maps.py [--sizes 100,300,700,1400] [--repeat 5]

A 640 x 512 OPENCV camera (the DJI thermal cameras' frame) looks straight down from 30 m and
80 m at a terrain of n x n vertices on 100 x 100 m (2 (n - 1)^2 triangles), and then at the sample
facade's ten triangles. For each case: the median milliseconds of a depth map each way (after
one to warm up), the minor page faults per map, and the largest depth difference between the
two (embree casts in float32). One process; numba's loops compiled before the clock starts.
"""

import argparse
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import extension_package  # noqa: E402,F401
from thermal_twin.thermal_addon.bake import edge_weights as ew  # noqa: E402
from thermal_twin.thermal_addon.base.blas_threads import serial_blas  # noqa: E402
from thermal_twin.thermal_addon.base.compiled import compiled_kernels  # noqa: E402
from thermal_twin.thermal_addon.base.conventions import Rigid3  # noqa: E402
from thermal_twin.thermal_addon.base.process_memory import keep_freed_memory  # noqa: E402
from thermal_twin.thermal_addon.camera.models import Camera  # noqa: E402

CAMERA = Camera("OPENCV", 640, 512, (700.0, 700.0, 320.0, 256.0, -0.1, 0.02, 0.001, -0.001))


def terrain(n: int):
    x, y = np.meshgrid(np.linspace(0, 100, n), np.linspace(0, 100, n))
    z = 3 * np.sin(x / 7) * np.cos(y / 9) + np.random.default_rng(0).normal(0, 0.05, x.shape)
    at = np.arange(n * n).reshape(n, n)
    a, b, c, d = at[:-1, :-1].ravel(), at[:-1, 1:].ravel(), at[1:, :-1].ravel(), at[1:, 1:].ravel()
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()]), np.concatenate(
        [np.column_stack([a, b, d]), np.column_stack([a, d, c])])


def timed(function, repeat):
    function()
    seconds, faults = [], []
    for _ in range(repeat):
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        t = time.perf_counter()
        out = function()
        seconds.append(time.perf_counter() - t)
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
    return out, 1e3 * float(np.median(seconds)), float(np.median(faults))


def row(label, vertices, faces, camera, cam_from_world, repeat):
    by_triangles = ew.SceneRays(vertices, faces)
    by_rays = ew.SceneRays(vertices, faces)
    by_triangles._rasterise, by_rays._rasterise = True, False
    a, ms_a, pf_a = timed(lambda: by_triangles.depth_map(camera, cam_from_world), repeat)
    b, ms_b, pf_b = timed(lambda: by_rays.depth_map(camera, cam_from_world), repeat)
    hit = np.isfinite(b)
    same = np.array_equal(hit, np.isfinite(a))
    diff = float(np.abs(a[hit] - b[hit]).max()) if hit.any() else 0.0
    print(f"  {label:<34} {len(faces):>9}  {ms_a:7.1f} ms {pf_a:6.0f}   {ms_b:7.1f} ms {pf_b:6.0f}   "
          f"{ms_b / ms_a:5.1f}x  {'same hits' if same else 'HITS DIFFER'}, depths within {diff:.1e} m")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,300,700,1400")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    keep_freed_memory(), serial_blas()  # as the command line runs
    kernels = compiled_kernels()
    if kernels is None:
        raise SystemExit("numba cannot run here: depth maps are embree's rays only")
    print(f"640 x 512 depth maps, {kernels.numba.get_num_threads()} threads; "
          f"RASTER_TRIANGLES = {ew.RASTER_TRIANGLES:,}")
    print(f"  {'scene':<34} {'triangles':>9}  {'by triangles (faults)':>21}   {'by embree rays':>17}")
    down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    for n in (int(s) for s in args.sizes.split(",")):
        vertices, faces = terrain(n)
        for height in (30.0, 80.0):
            row(f"terrain {n} x {n}, from {height:.0f} m", vertices, faces, CAMERA,
                Rigid3(down, -down @ np.array([50.0, 50.0, height])), args.repeat)
    facade_row(args.repeat)


def facade_row(repeat):
    """The sample facade's mesh as a bake sees it (Blender's import) and its first thermal view."""
    import bpy

    from thermal_twin.thermal_addon.bake.pairing import pair_views
    from thermal_twin.thermal_addon.io.colmap import read_model
    from thermal_twin.thermal_addon.scene.mesh_arrays import world_triangles
    from thermal_twin.thermal_addon.scene.mesh_import import import_mesh
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "facade" / "survey_known_line.toml")
    bpy.ops.wm.read_homefile(use_empty=True)
    view = pair_views(survey, read_model(survey.colmap))[0][0]
    vertices, faces = world_triangles(import_mesh(survey.mesh)[0])
    row(f"the sample facade ({view.camera.model})", vertices, faces, view.camera, view.thermal_from_world, repeat)


if __name__ == "__main__":
    main()
