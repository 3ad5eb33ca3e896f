"""Bake time and peak memory against the number of views and the texture size, with the fit.

    .venv/bin/python bench/scale.py [--views 10 30 100] [--sizes 512 1024 2048 4096]
                                    [--engine cameralight|projection]

Each cell is its own process (peak RSS from getrusage), baking the first N views of the facade
(views cycled beyond its 42), mean fusion with only the mean accumulated, as `thermal bake` does
for a mean-fused survey. Prints the table, then a least-squares fit of the bake time
t = a + b * views + c * texels + d * views * texels (a view's own cost, the texture's setup, and
every view over every texel: the expected growth) with its
residuals, and of the memory against texels (the accumulators; views should not add).
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SURVEY = ROOT / "sample_scenes" / "facade" / "survey_known_line.toml"

CELL = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)
import bpy
from thermal_twin.thermal_addon.app import bake_run, survey_scene
from thermal_twin.thermal_addon.survey.schema import load_survey
survey = load_survey({survey!r}).with_bake(resolution={res}, fusion="mean", engine={engine!r})
bpy.ops.wm.read_homefile(use_empty=True)
sd = survey_scene.build_scene(survey, None, progress=None)
views = sd.views
sd.views = [views[k % len(views)] for k in range({views})]
t = time.perf_counter()
result = bake_run.bake_survey(sd, modes=("mean",))  # what `thermal bake` keeps for a mean-fused survey
print(json.dumps({{"bake_s": time.perf_counter() - t, "per_view_s": result.timings["bake_s"] / {views},
                   "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def cell(views, res, engine):
    code = CELL.format(root=str(ROOT), survey=str(SURVEY), res=res, views=views, engine=engine)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, nargs="+", default=[10, 30, 100])
    parser.add_argument("--sizes", type=int, nargs="+", default=[512, 1024, 2048, 4096])
    parser.add_argument("--engine", choices=("cameralight", "projection"), default="cameralight")
    args = parser.parse_args(argv)
    rows = []
    print(f"{args.engine} engine, facade, mean fusion")
    print(f"{'views':>6} {'texture':>8} {'bake s':>9} {'s/view':>8} {'peak MB':>9}")
    for res in args.sizes:
        for n in args.views:
            r = cell(n, res, args.engine)
            rows.append((n, res, r["bake_s"], r["peak_mb"]))
            print(f"{n:>6} {res:>7}^2 {r['bake_s']:>9.1f} {r['per_view_s']:>8.2f} {r['peak_mb']:>9.0f}", flush=True)
    n, res, t, mem = (np.array(c, float) for c in zip(*rows))
    if len(set(n)) < 2 or len(set(res)) < 2 or len(rows) < 5:
        print("\n(fewer cells than the fits' terms need: no fit)")
        return
    work = n * res**2
    # a process's fixed cost, a view's own (its depth map: a ray per pixel, whatever the texture),
    # the texture's setup (POSITION/NORMAL bakes, tiles) and every view over every texel; fitted to
    # relative residuals, so that the small cells count as much as the large
    a = np.column_stack([np.ones_like(work), n, res**2, work])
    (t0, per_view, per_texel, per), *_ = np.linalg.lstsq(a / t[:, None], np.ones_like(t), rcond=None)
    fit = a @ np.array([t0, per_view, per_texel, per])
    print(f"\nbake time ~ {t0:.1f} s + {per_view:.3f} s per view + {per_texel * 1e6:.2f} s per megatexel + "
          f"{per * 1e9:.1f} s per 1e9 view-texels; max residual {np.max(np.abs(t - fit) / t) * 100:.0f} %")
    b = np.column_stack([np.ones_like(res), res**2, n])
    (m0, m_tex, m_view), *_ = np.linalg.lstsq(b, mem, rcond=None)
    print(f"peak memory ~ {m0:.0f} MB + {m_tex * 1e6:.1f} MB per megatexel + {m_view:.2f} MB per view")


if __name__ == "__main__":
    main()
