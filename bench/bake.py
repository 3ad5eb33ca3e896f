"""Bake speed, memory and accuracy on the facade, with baselines measured in the same run.

    .venv/bin/python bench/bake.py [--resolution 2048] [--views 12] [--mem-resolution 1024] [--meshlab]

Prints:
- seconds per view of our CameraLight bake, and of a plain Cycles DIFFUSE bake of the same object
  at the same resolution with one ordinary point light (the floor: what any Cycles bake costs),
  and their ratio (target <= 1.3); where our time goes (Cycles, read-back, fusion: target <= 10 %);
- peak memory of a bake with 20 and with 60 views (views cycled), each in its own process
  (must not grow with the views beyond the texture buffers);
- with --meshlab: the same job through MeshLab (pymeshlab's raster projection on undistorted
  8-bit images, run headless under xvfb as DESIGN.md says), its seconds per view and its RMSE
  against the truth beside ours (see bench/meshlab_project.py).
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SURVEY = ROOT / "sample_scenes" / "facade" / "survey_known_line.toml"

TIMING = r"""
import json, sys, time
sys.path.insert(0, {root!r})
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)
sys.path.insert(0, {root!r} + "/bench")
import bpy
from plain_cycles import plain_bake_seconds
from thermal_twin.thermal_addon.app import bake_run, survey_scene
from thermal_twin.thermal_addon.survey.schema import load_survey
from thermal_twin.thermal_addon.bake.pairing import parse_shard
survey = load_survey({survey!r}).with_bake(resolution={res})
bpy.ops.wm.read_homefile(use_empty=True)
t = time.perf_counter()
sd = survey_scene.build_scene(survey, parse_shard("0:{views}", 999), progress=None)
build_s = time.perf_counter() - t
result = bake_run.bake_survey(sd)
tm = result.timings
plain = plain_bake_seconds(sd, {res}, "CPU", {plain})  # the floor (bench/plain_cycles.py)
print(json.dumps({{"views": len(result.views), "build_s": build_s, "timings": tm,
                   "plain_per_bake_s": plain}}))
"""

MEMORY = r"""
import json, resource, sys
sys.path.insert(0, {root!r})
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)
import bpy
from thermal_twin.thermal_addon.app import bake_run, survey_scene
from thermal_twin.thermal_addon.survey.schema import load_survey
from thermal_twin.thermal_addon.scene.bake import bake_views
from thermal_twin.thermal_addon.survey.schema import BakeSettings
survey = load_survey({survey!r}).with_bake(resolution={res})
bpy.ops.wm.read_homefile(use_empty=True)
sd = survey_scene.build_scene(survey, progress=None)
views = [sd.views[i % len(sd.views)] for i in range({views})]
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
result = bake_views(bpy.context.scene, sd.target, views, BakeSettings(resolution={res}))
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({{"views": {views}, "peak_rss_mb": after / 1024, "bake_growth_mb": (after - before) / 1024,
                   "fusion_mb": result.fusion.nbytes / 2**20}}))
"""


def run(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--resolution", type=int, default=2048)
    parser.add_argument("--views", type=int, default=12)
    parser.add_argument("--mem-resolution", type=int, default=1024)
    parser.add_argument("--meshlab", action="store_true", help="also run MeshLab's raster projection")
    args = parser.parse_args()

    t = run(TIMING.format(root=str(ROOT), survey=str(SURVEY), res=args.resolution, views=args.views, plain=3))
    n, tm = t["views"], t["timings"]
    ours = tm["total_s"] / n
    cycles = tm["bake_s"] / n
    print(f"facade, {args.resolution}^2 texels, {n} views (CPU, {sys.platform})")
    print(f"  our bake per view            {ours:8.2f} s  (Cycles {cycles:.2f}, read-back "
          f"{tm['readback_s'] / n:.2f}, fusion {tm['fusion_s'] / n:.2f}; one-off setup {tm['setup_s']:.1f} s)")
    print(f"  plain Cycles diffuse bake     {t['plain_per_bake_s']:8.2f} s  (the floor)")
    print(f"  ratio ours / plain            {ours / t['plain_per_bake_s']:8.2f}   (target <= 1.3)")
    print(f"  fusion share of bake time     {tm['fusion_s'] / tm['total_s']:8.1%}   (target <= 10 %)")
    print(f"  scene build (projectors, depth maps for edge weights) {t['build_s']:.1f} s")
    for views in (20, 60):
        m = run(MEMORY.format(root=str(ROOT), survey=str(SURVEY), res=args.mem_resolution, views=views))
        print(f"  memory, {views:2d} views at {args.mem_resolution}^2: peak RSS {m['peak_rss_mb']:7.0f} MB, "
              f"growth during the bake {m['bake_growth_mb']:6.0f} MB, fusion buffers {m['fusion_mb']:5.0f} MB")
    if args.meshlab:
        subprocess.run([sys.executable, str(ROOT / "bench" / "meshlab_project.py"), "--resolution",
                        str(args.resolution)], check=True)


if __name__ == "__main__":
    main()
