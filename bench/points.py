"""Point twins against the mesh bake of the same survey, measured in this run, each cell in a
process of its own.

    .venv/bin/python bench/points.py [--spacings 0.02,0.01] [--views 42] [--resolution 1024]

Per cloud spacing (the sample facade sampled by sample_scenes/facade_points): points, one-off
costs (neighbours and normals, their orientation by the views), seconds per view and per view
per million points, peak memory, and the per-point RMSE against the truth (seen by >= 3 views,
3 cm from boundaries and creases). The baseline: the projection engine's mesh bake of the same
survey and views (seconds per view at --resolution, its interior RMSE).
"""

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from engines import CELL, run  # noqa: E402  (the engines bench's mesh cell, and its process runner)

POINTS = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
import extension_package  # noqa: F401
import numpy as np
from pathlib import Path
from sample_scenes.facade_points.generate import generate
from thermal_twin.thermal_addon.app.point_bake import bake_points
from thermal_twin.thermal_addon.io.colmap import read_model
from thermal_twin.thermal_addon.io.point_clouds import read_cloud
from thermal_twin.thermal_addon.survey.schema import load_survey
from thermal_twin.thermal_addon.bake.pairing import pair_views

out = Path({out!r})
generate(out, {spacing})
survey = load_survey(out / "survey.toml")
cloud = read_cloud(out / "cloud.ply")
views = pair_views(survey, read_model(survey.colmap))[0][:{views}]
t = time.perf_counter()
result = bake_points(survey, cloud, views)
wall = time.perf_counter() - t
fused = result.fusion.result("median")
truth = np.load(out / "truth.npz")
from sample_scenes.facade.generate import SLOPE as slope, INTERCEPT as intercept
ok = (fused.count >= 3) & truth["interior"] & np.isfinite(fused.value)
e = fused.value[ok] * slope + intercept - truth["temperature_c"][ok]
print(json.dumps({{"points": len(cloud), "views": len(views), "timings": result.timings, "wall_s": wall,
                   "rmse_c": float(np.sqrt(np.mean(e ** 2))), "checked": int(ok.sum()),
                   "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""

def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spacings", default="0.02,0.01")
    parser.add_argument("--views", type=int, default=42)
    parser.add_argument("--resolution", type=int, default=1024)
    args = parser.parse_args()
    survey = str(ROOT / "sample_scenes" / "facade" / "survey.toml")
    mesh = run(CELL.format(root=str(ROOT), survey=survey, res=args.resolution, engine="projection", device="CPU",
                           views=args.views, plain=False))
    # per view as the clouds' column counts it: the bake and the fusion, not the one-off setup
    mesh_per_view = (mesh["timings"]["bake_s"] + mesh["timings"]["fusion_s"]) / mesh["views"]
    print(f"mesh bake (projection engine, {args.resolution}^2): "
          f"{mesh_per_view:.3f} s/view with fusion, setup {mesh['timings']['setup_s']:.1f} s, "
          f"interior RMSE {mesh['rmse_c']:.4f} C")
    print(f"{'spacing':>8} {'points':>9} {'setup s':>8} {'s/view':>7} {'s/view/Mpt':>10} {'x mesh':>7} "
          f"{'RMSE C':>7} {'peak MB':>8}")
    for spacing in (float(s) for s in args.spacings.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            r = run(POINTS.format(root=str(ROOT), out=tmp, spacing=spacing, views=args.views))
        t = r["timings"]
        setup = t["neighbours_s"] + t.get("orientation_s", 0.0)
        per_view = (t["bake_s"] + t["fusion_s"]) / r["views"]
        print(f"{spacing:>8.3f} {r['points']:>9} {setup:>8.1f} {per_view:>7.2f} {per_view / r['points'] * 1e6:>10.2f} "
              f"{per_view / mesh_per_view:>7.2f} {r['rmse_c']:>7.4f} {r['peak_rss_mb']:>8.0f}")


if __name__ == "__main__":
    main()
