"""`thermal bake` on one machine against the same bake on a local Dask cluster of workers.

    .venv/bin/python bench/cluster.py [--survey SURVEY.toml] [--resolution 1024] [--workers 2]
                                      [--shard-size 11] [--engine projection|cameralight]

Runs, one after the other, each into an empty folder and with no view cache: the plain command
(`python -m thermal_addon bake`), then the same command with `--cluster` on a Dask LocalCluster
of --workers processes of one thread each (each shard a fresh `bake-request` process on a
worker, as on a farm: bpy starts, the scene is built, the shard's views baked into its cache),
the client fusing the shards. Prints the wall seconds of both, the ratio, and checks that the
two twins hold the same floats. The cluster pays bpy's start and the scene build once per
shard, so on one machine its gain is only what the local run leaves of the cores idle; on many
machines it is the shards run side by side.
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SURVEY = ROOT / "sample_scenes" / "facade" / "survey_known_line.toml"


def bake(survey: Path, out: Path, resolution: int, engine: str, extra=()) -> float:
    command = [sys.executable, "-m", "thermal_addon", "bake", str(survey), "--out", str(out), "--resolution",
               str(resolution), "--engine", engine, *extra]
    t = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    return time.perf_counter() - t


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--survey", type=Path, default=SURVEY)
    parser.add_argument("--resolution", type=int, default=1024)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--shard-size", type=int, default=11)
    parser.add_argument("--engine", choices=("projection", "cameralight"), default="projection")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from distributed import LocalCluster

    import extension_package  # noqa: F401  (the library as thermal_twin.thermal_addon)
    from thermal_twin.thermal_addon.io.outputs import read_exr

    with tempfile.TemporaryDirectory() as tmp:
        local = bake(args.survey, Path(tmp) / "local", args.resolution, args.engine, ("--no-cache",))
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            farm = bake(args.survey, Path(tmp) / "farm", args.resolution, args.engine,
                        ("--cluster", cluster.scheduler_address, "--shard-size", str(args.shard_size)))
            shards = len(list((Path(tmp) / "farm" / "shards").iterdir()))
        same = all(np.array_equal(read_exr(Path(tmp) / "local" / n), read_exr(Path(tmp) / "farm" / n), equal_nan=True)
                   for n in ("temperature.exr", "views.exr"))
    print(f"{args.survey.parent.name}/{args.survey.name}, {args.resolution}^2, {args.engine} engine")
    print(f"{'run':<44} {'wall s':>8} {'ratio':>7}")
    print(f"{'one process (--no-cache)':<44} {local:>8.1f} {1.0:>7.2f}")
    print(f"{f'--cluster: {args.workers} workers, {shards} shards of {args.shard_size}':<44} {farm:>8.1f} "
          f"{local / farm:>7.2f}")
    print(f"the two twins hold the same floats: {same}")


if __name__ == "__main__":
    main()
