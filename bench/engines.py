"""The two engines side by side on the sample facade, with the plain Cycles bake as the floor,
all measured in this run; each cell in a process of its own.

    .venv/bin/python bench/engines.py [--resolutions 1024,2048] [--views 42] [--device CPU]

Per resolution: seconds per view (the mean over the views, and the median view with its decode
and fusion: on a machine whose memory is slow to page in, the first views of a process cost more)
of the CameraLight bake, of the projection engine and of a plain Cycles DIFFUSE bake of the same
object (one point light), the ratios, one-off setup ("with decode and fusion" includes the texels'
medians taken at the end, shared out over the views), and
the accuracy of each engine against the facade's analytic truth (noisy survey, median fusion,
interior texels fused from >= 3 views: RMSE and p99). The per-view split counts a view's depth map
and weights at their thread's wall time in the scene build (beside the projectors' creation), and
prints beside it what they take alone, made again for each view after the bake. With --meshlab, MeshLab's raster
projection of the same views at each size runs too (bench/meshlab_project.py, needs pymeshlab under xvfb).
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CELL = r"""
import json, sys, time
sys.path.insert(0, {root!r})
import extension_package  # noqa: F401
from thermal_twin.thermal_addon.base.blas_threads import serial_blas
from thermal_twin.thermal_addon.base.process_memory import keep_freed_memory
keep_freed_memory(), serial_blas()  # as the command line runs
sys.path.insert(0, {root!r} + "/bench")
import bpy, numpy as np
from plain_cycles import plain_bake_seconds
from sample_scenes.facade import generate as facade
from sample_scenes.reference import texel_truth
from thermal_twin.thermal_addon.app import bake_run, survey_scene
from thermal_twin.thermal_addon.base.compiled import kernels_in_use
from thermal_twin.thermal_addon.survey.schema import load_survey

survey = load_survey({survey!r}).with_bake(resolution={res}, engine={engine!r}, device={device!r})
bpy.ops.wm.read_homefile(use_empty=True)
t = time.perf_counter()
sd = survey_scene.build_scene(survey, slice(0, {views}), progress=None)
build_s = time.perf_counter() - t
result = bake_run.bake_survey(sd)
t = time.perf_counter()
fused = result.fusion.result("median")
median_s = time.perf_counter() - t
# the depth map and weights of each view again, alone in the process (in the scene build they run
# on a thread beside the projectors' creation, and their seconds there are that thread's wall time)
from thermal_twin.thermal_addon.bake.edge_weights import SceneRays, pixel_rays, weight_image
from thermal_twin.thermal_addon.scene.mesh_arrays import triangle_components, world_triangles
rays = SceneRays(*world_triangles(sd.target), labels=triangle_components(sd.target))
t = time.perf_counter()
for view, _ in sd.views:
    depth, labels = rays.depth_and_labels(view.camera, view.thermal_from_world, pixel_rays(view.camera))
    weight_image(depth, survey.bake.edge_margin_px, labels, survey.bake.component_edge_px)
weights_alone_s = (time.perf_counter() - t) / len(sd.views)
truth = texel_truth(facade, {res})
err = result.texture(fused.value * facade.SLOPE + facade.INTERCEPT) - truth["truth"]
views = result.texture(fused.count.astype(np.float32), 0.0)
interior = np.isfinite(err) & truth["interior"] & (views >= 3)
e = err[interior]
plain = plain_bake_seconds(sd, {res}, {device!r}) if {plain} else None  # bench/plain_cycles.py
print(json.dumps({{"views": len(result.views), "build_s": build_s,
                   "median_view_s": float(np.median([r.seconds for r in result.views])),
                   "weights_alone_s": weights_alone_s,
                   "kernels": kernels_in_use(), "timings": result.timings, "plain_s": plain, "median_s": median_s,
                   "scene_timings": {{k: sd.timings[k] for k in ("decode_s", "weights_s")}},
                   "rmse_c": float(np.sqrt(np.mean(e ** 2))), "p99_c": float(np.percentile(np.abs(e), 99)),
                   "interior_texels": int(interior.sum())}}))
"""


def run(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        raise SystemExit(out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", default="1024,2048")
    parser.add_argument("--views", type=int, default=42)
    parser.add_argument("--device", choices=("CPU", "GPU"), default="CPU")
    parser.add_argument("--meshlab", action="store_true")
    args = parser.parse_args()
    survey = ROOT / "sample_scenes" / "facade" / "survey_known_line.toml"
    print(f"facade, noisy, median fusion, {args.views} views, device {args.device} ({sys.platform})")
    for res in (int(r) for r in args.resolutions.split(",")):
        cells = {engine: run(CELL.format(root=str(ROOT), survey=str(survey), res=res, engine=engine,
                                         device=args.device, views=args.views, plain=engine == "cameralight"))
                 for engine in ("cameralight", "projection")}
        plain = cells["cameralight"]["plain_s"]
        print(f"  {res}^2 texels (plain Cycles diffuse bake of the same object: {plain:.2f} s per bake)")
        for engine, c in cells.items():
            per_view = c["timings"]["bake_s"] / c["views"]
            total = (c["timings"]["total_s"] + c["median_s"]) / c["views"]
            kernels = f" [{c['kernels']}]" if engine == "projection" else ""
            print(f"    {engine:<12} {per_view:6.2f} s per view ({per_view / plain:4.2f}x plain Cycles){kernels}, "
                  f"{total:6.2f} s with decode and fusion (median view {c['median_view_s']:.2f} s; the medians "
                  f"at the end {c['median_s']:.2f} s); "
                  f"setup {c['timings']['setup_s']:.1f} s, scene "
                  f"{c['build_s']:.1f} s; interior RMSE {c['rmse_c']:.4f} C, p99 {c['p99_c']:.4f} C "
                  f"({c['interior_texels']} texels)")
        print("    per view, the issue's split (seconds: the view's bake + depth map and edge weights + "
              "decoding its samples and fusing them + reading its image = all of it):")
        for engine, c in cells.items():
            n, t, st = c["views"], c["timings"], c["scene_timings"]
            split = [t["bake_s"] / n, st["weights_s"] / n, t["fusion_s"] / n, st["decode_s"] / n]
            print(f"    {engine:<12} " + " + ".join(f"{x:.3f}" for x in split) + f" = {sum(split):.3f} s "
                  f"(the depth map and weights alone: {c['weights_alone_s']:.3f} s a view)")
        speedup = cells["cameralight"]["timings"]["bake_s"] / max(cells["projection"]["timings"]["bake_s"], 1e-9)
        print(f"    projection engine: {speedup:.1f}x faster per view than the CameraLight bake")
        if args.meshlab:  # the same views at the same texture size
            subprocess.run([sys.executable, str(ROOT / "bench" / "meshlab_project.py"), "--resolution", str(res),
                            "--views", str(args.views)], check=True)


if __name__ == "__main__":
    main()
