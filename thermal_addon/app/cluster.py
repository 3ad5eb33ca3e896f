"""`bake --cluster ADDRESS`: view shards on a Dask distributed cluster, fused here bit for bit.

Each task runs `python -m thermal_addon bake SURVEY --views A:B --cache-only` in a fresh process
on a worker (the bpy module is one global Blender session per process, so every shard gets its
own), writing DIR/shards/NNNN/cache; the client then fuses the shard caches exactly as `fuse`
does. A task is a plain command line, so workers need this library and the survey's files at the
same paths as the client (a shared filesystem; `--worker-python` names the workers' Python),
not this package pickled into them. Dask is optional (`pip install "dask[distributed]"`).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from ..base.errors import InputError
from ..io.outputs import holds_output
from .console import console

LIBRARY_ROOT = Path(__file__).resolve().parents[2]  # the folder `python -m thermal_addon` runs from


def shard_specs(n_views: int, shard_size: int) -> list[str]:
    if shard_size < 1:
        raise InputError(f"--shard-size must be >= 1, got {shard_size}")
    return [f"{a}:{min(a + shard_size, n_views)}" for a in range(0, n_views, shard_size)]


def shard_command(python: str, survey: str, out: str, views: str, overrides: dict) -> list[str]:
    cmd = [python, "-m", "thermal_addon", "bake", survey, "--out", out, "--views", views, "--cache-only"]
    for flag, key in (("--resolution", "resolution"), ("--fusion", "fusion"), ("--max-incidence", "max_incidence_deg"),
                      ("--device", "device"), ("--engine", "engine")):
        if overrides.get(key) is not None:
            cmd += [flag, str(overrides[key])]
    return cmd


@holds_output(lambda args: args.out)  # the shards' folders are inside it: one cluster run at a time
def bake_on_cluster(args) -> dict:
    """Shards over the cluster at args.cluster, then the fuse into args.out."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InputError('--cluster needs Dask: pip install "dask[distributed]"') from None
    from ..bake.pairing import pair_views
    from ..io.colmap import read_model
    from ..survey.schema import load_survey
    from .bake_run import resolved_survey, run_fuse

    overrides = {k: getattr(args, k, None) for k in ("resolution", "fusion", "max_incidence_deg", "device", "engine")}
    survey = load_survey(args.survey).with_bake(**overrides)
    if survey.bake.resolution == "auto":  # sized once here: every shard and the fuse bake the same texture
        survey, _ = resolved_survey(survey)
        overrides["resolution"] = survey.bake.resolution
    n = len(pair_views(survey, read_model(survey.colmap))[0])
    out = Path(args.out).resolve()
    shards = [out / "shards" / f"{k:04d}" for k in range(len(shard_specs(n, args.shard_size)))]
    try:
        client = Client(args.cluster, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--cluster {args.cluster}: cannot reach the Dask scheduler ({exc})") from None
    python = args.worker_python or sys.executable
    specs = shard_specs(n, args.shard_size)
    with client:
        futures = [client.submit(subprocess.run, shard_command(python, str(survey.path), str(d), spec, overrides),
                                 capture_output=True, text=True, cwd=str(LIBRARY_ROOT), pure=False,
                                 key=f"thermal-shard-{spec}-{out}")
                   for d, spec in zip(shards, specs)]
        spec_of = {f.key: spec for f, spec in zip(futures, specs)}
        started = time.perf_counter()
        for k, future in enumerate(as_completed(futures), start=1):  # each shard said as it finishes
            status = "done" if future.result().returncode == 0 else f"FAILED (exit {future.result().returncode})"
            console.line(f"shard {k}/{len(futures)} (views {spec_of[future.key]}) {status}, "
                         f"{time.perf_counter() - started:.1f} s")
        done = client.gather(futures)
    failed = [(spec, p) for spec, p in zip(shard_specs(n, args.shard_size), done) if p.returncode != 0]
    if failed:
        spec, p = failed[0]
        tail = "\n".join((p.stderr or "").strip().splitlines()[-5:])
        raise RuntimeError(f"{len(failed)} of {len(done)} shards failed; views {spec}: exit {p.returncode}\n{tail}")
    fuse_args = argparse.Namespace(shards=[str(d) for d in shards], out=str(out), survey=str(survey.path),
                                   no_cache=False, json=False)
    report = run_fuse(fuse_args)
    report["cluster"] = {"address": str(args.cluster), "shards": len(shards), "worker_python": python}
    return report
