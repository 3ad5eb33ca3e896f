"""The real DJI survey (../shared/datasets/dji_m2ea_nadir) baked end to end three times into one
folder, each as the `thermal bake` command in a process of its own: a first run, an unchanged
rerun (the folder is up to date: nothing is done), and a forced rerun (`--force`: every view from
the per-view cache, the outputs made again): where the seconds go, and each rerun's ratio to the
first.

    .venv/bin/python bench/real.py [--engine projection] [--resolution 1024]

Columns: decoding the R-JPEGs to degrees C (dji-thermal-cli), the edge weights (a depth map per
view), the whole scene building (mesh import, decoding, weights, projectors), the views (setup,
bake, read-back, fusion), the output files (but the .blend), and the process's wall time.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

from demo_real import DATA, SURVEY, make_terrain  # noqa: E402  (the demo's terrain and survey)

COLUMNS = ("decode_s", "weights_s", "scene_s", "setup_s", "bake_s", "readback_s", "fusion_s", "outputs_s")


def bake(survey: Path, out: Path, engine: str, *more) -> dict:
    t = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "thermal_addon", "bake", str(survey), "--out", str(out),
                          "--engine", engine, "--json", *more], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if run.returncode != 0:
        raise SystemExit(run.stderr[-3000:])
    if json.loads(run.stdout).get("up_to_date"):
        return {"process_s": wall, "cache": {}, "note": "up to date: nothing done"}
    report = json.loads((out / "report.json").read_text())
    return {**report["timings"], "process_s": wall, "cache": report.get("cache", {})}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engine", choices=("cameralight", "projection"), default="projection")
    parser.add_argument("--resolution", type=int, default=1024)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        make_terrain(tmp)
        survey = tmp / "survey.toml"
        survey.write_text(SURVEY.format(colmap=DATA / "colmap_sparse", images=DATA / "images",
                                        resolution=args.resolution, harmonise="none"))
        first = bake(survey, tmp / "twin", args.engine)
        again = bake(survey, tmp / "twin", args.engine)
        forced = bake(survey, tmp / "twin", args.engine, "--force")
    print(f"real DJI survey, 33 views, {args.resolution}^2, {args.engine} engine (seconds)")
    print(f"{'run':<8}" + "".join(f"{c[:-2]:>10}" for c in COLUMNS) + f"{'process':>10}  cache")
    for name, r in (("first", first), ("rerun", again), ("--force", forced)):
        cache = r["cache"]
        print(f"{name:<8}" + "".join(f"{r.get(c, 0.0):>10.2f}" for c in COLUMNS) + f"{r['process_s']:>10.2f}  "
              + (r.get("note") or f"{cache.get('views_from_cache', 0)} cached, {cache.get('views_baked', 0)} baked"))
    print(f"rerun / first: {again['process_s'] / first['process_s']:.3f}; "
          f"--force / first: {forced['process_s'] / first['process_s']:.2f}")


if __name__ == "__main__":
    main()
