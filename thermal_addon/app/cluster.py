"""`bake --cluster ADDRESS`: view shards on a Dask distributed cluster, fused here bit for bit.

Each task runs `python -m thermal_addon bake-request DIR/shards/NNNN/request.json` in a fresh process on a
worker (the bpy module is one global Blender session per process, so every shard gets its own):
the shard's BakeRequest (views A:B, cache only), which the client writes, not a command line
rebuilt from settings. It fills DIR/shards/NNNN/cache; the client then fuses the shard caches
exactly as `fuse` does. Workers need this library and the survey's files at the same paths as the
client (a shared filesystem; `--worker-python` names the workers' Python), not this package
pickled into them. Dask is optional (`pip install "dask[distributed]"`).
"""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from ..base.errors import InputError
from ..io.outputs import atomic_path, holds_output
from .console import console
from .requests import BakeRequest, ClusterRequest, FuseRequest

LIBRARY_ROOT = Path(__file__).resolve().parents[2]  # the folder `python -m thermal_addon` runs from


def shard_specs(n_views: int, shard_size: int) -> list[str]:
    if shard_size < 1:
        raise InputError(f"--shard-size must be >= 1, got {shard_size}")
    return [f"{a}:{min(a + shard_size, n_views)}" for a in range(0, n_views, shard_size)]


def shard_command(python: str, request_file: Path) -> list[str]:
    """The worker's command: run the shard's request file (BakeRequest.to_json)."""
    return [python, "-m", "thermal_addon", "bake-request", str(request_file)]


@holds_output(lambda request: request.bake.out)  # the shards' folders are inside it: one cluster run at a time
def bake_on_cluster(request: ClusterRequest) -> dict:
    """Shards of request.bake over the Dask scheduler at request.address, then the fuse into its out."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InputError('--cluster needs Dask: pip install "dask[distributed]"') from None
    from ..bake.pairing import pair_views
    from ..io.colmap import read_model
    from ..survey.schema import load_survey
    from .bake_run import resolved_survey, run_fuse

    bake = request.bake
    overrides = bake.overrides
    survey = overrides.applied(load_survey(bake.survey))
    if survey.bake.resolution == "auto":  # sized once here: every shard and the fuse bake the same texture
        survey, _ = resolved_survey(survey)
        overrides = replace(overrides, resolution=survey.bake.resolution)
    n = len(pair_views(survey, read_model(survey.colmap))[0])
    out = Path(bake.out).resolve()
    specs = shard_specs(n, request.shard_size)
    shards = [out / "shards" / f"{k:04d}" for k in range(len(specs))]
    try:
        client = Client(request.address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--cluster {request.address}: cannot reach the Dask scheduler ({exc})") from None
    python = request.worker_python or sys.executable
    files = []
    for d, spec in zip(shards, specs):  # each shard's request, in its folder
        d.mkdir(parents=True, exist_ok=True)
        files.append(d / "request.json")
        shard = BakeRequest(survey.path, d, overrides, views=spec, cache_only=True)
        with atomic_path(files[-1]) as tmp:
            tmp.write_text(shard.to_json())
    with client:
        futures = [client.submit(subprocess.run, shard_command(python, f),
                                 capture_output=True, text=True, cwd=str(LIBRARY_ROOT), pure=False,
                                 key=f"thermal-shard-{spec}-{out}")
                   for f, spec in zip(files, specs)]
        spec_of = {f.key: spec for f, spec in zip(futures, specs)}
        started = time.perf_counter()
        for k, future in enumerate(as_completed(futures), start=1):  # each shard said as it finishes
            status = "done" if future.result().returncode == 0 else f"FAILED (exit {future.result().returncode})"
            console.line(f"shard {k}/{len(futures)} (views {spec_of[future.key]}) {status}, "
                         f"{time.perf_counter() - started:.1f} s")
        done = client.gather(futures)
    failed = [(spec, p) for spec, p in zip(specs, done) if p.returncode != 0]
    if failed:
        spec, p = failed[0]
        tail = "\n".join((p.stderr or "").strip().splitlines()[-5:])
        raise RuntimeError(f"{len(failed)} of {len(done)} shards failed; views {spec}: exit {p.returncode}\n{tail}")
    cluster = {"address": str(request.address), "shards": len(shards), "worker_python": python}
    return run_fuse(FuseRequest(tuple(shards), out, survey.path), extra={"cluster": cluster})  # in report.json too
