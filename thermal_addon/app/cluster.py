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
import threading
import time
from dataclasses import replace
from pathlib import Path

from ..base.errors import InputError
from ..io.outputs import atomic_path, check_output_folder, holds_output
from .console import console
from .requests import BakeRequest, ClusterRequest, FuseRequest

LIBRARY_ROOT = Path(__file__).resolve().parents[2]  # the folder `python -m thermal_addon` runs from
CONNECT_S = 30  # to reach the scheduler and hear it answer as one
WORKER_WAIT_S = 120  # for the first worker to join a scheduler that has none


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
        from distributed import as_completed
    except ImportError:
        raise InputError('--cluster needs Dask: pip install "dask[distributed]"') from None
    from ..bake.pairing import pair_views
    from ..io.colmap import read_model
    from ..survey.schema import load_survey
    from .bake_run import resolved_survey, run_fuse
    from .run_key import input_paths, run_key, up_to_date

    bake = request.bake
    overrides = bake.overrides
    survey = overrides.applied(load_survey(bake.survey))
    out = Path(bake.out).resolve()
    check_output_folder(out, input_paths(survey))  # before a shard's folder is made in it
    key = run_key(survey, {"command": "bake"}, out)  # a local bake's: the cluster's twin is the same floats
    if not bake.force:
        report = up_to_date(out, key)
        if report is not None:  # decided before any shard runs
            return {**report, "up_to_date": True}
    if survey.bake.resolution == "auto":  # sized once here: every shard and the fuse bake the same texture
        survey, _ = resolved_survey(survey)
        overrides = replace(overrides, resolution=survey.bake.resolution)
    n = len(pair_views(survey, read_model(survey.colmap))[0])
    specs = shard_specs(n, request.shard_size)
    shards = [out / "shards" / f"{k:04d}" for k in range(len(specs))]
    client = _client(request.address)
    python = request.worker_python or sys.executable
    files = []
    for d, spec in zip(shards, specs):  # each shard's request, in its folder
        d.mkdir(parents=True, exist_ok=True)
        files.append(d / "request.json")
        shard = BakeRequest(survey.path, d, overrides, views=spec, cache_only=True)
        with atomic_path(files[-1]) as tmp:
            tmp.write_text(shard.to_json())
    with client:
        _wait_for_a_worker(client, request.address)
        futures = [client.submit(subprocess.run, shard_command(python, f),
                                 capture_output=True, text=True, cwd=str(LIBRARY_ROOT), pure=False,
                                 key=f"thermal-shard-{spec}-{out}")
                   for f, spec in zip(files, specs)]
        spec_of = {f.key: spec for f, spec in zip(futures, specs)}
        started = time.perf_counter()
        for k, future in enumerate(as_completed(futures), start=1):  # each shard said as it finishes
            if isinstance(future.exception(), OSError):  # the worker could not start the shard's process
                raise InputError(f"--worker-python {python}: a worker cannot run it ({future.exception()})")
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
    return run_fuse(FuseRequest(tuple(shards), out, survey.path, force=True),  # the shards ran: fused, not "up to date"
                    extra={"cluster": cluster, "run_key": key})


def _client(address: str):
    """A Dask client of the scheduler at `address`, or an InputError naming it. Dask's own timeout
    bounds the TCP connection but not the handshake after it: a port where something else listens
    (the dashboard's, a web server) held the client for good, and a garbled answer raised whatever
    its decoding did (a MemoryError). So the client is made on a thread of its own, waited for
    CONNECT_S, and left behind (a daemon) if it never answers."""
    from distributed import Client

    made = {}

    def connect():
        try:
            made["client"] = Client(address, timeout="10s")
        except Exception as exc:  # noqa: BLE001 - a bad address, a refused or garbled connection: all bad input
            made["error"] = exc

    thread = threading.Thread(target=connect, name="dask connect", daemon=True)
    thread.start()
    thread.join(CONNECT_S)
    if thread.is_alive():
        raise InputError(f"--cluster {address}: no Dask scheduler answered there in {CONNECT_S} s (the scheduler's "
                         "address, as `dask scheduler` prints it: tcp://HOST:8786, not its dashboard's)")
    if "error" in made:
        raise InputError(f"--cluster {address}: cannot reach a Dask scheduler there ({made['error']})")
    return made["client"]


def _wait_for_a_worker(client, address: str):
    """Returns once the scheduler has a worker; a scheduler without any for WORKER_WAIT_S is an
    InputError (the shards would wait for good, saying nothing)."""
    if client.scheduler_info().get("workers"):
        return
    console.line(f"waiting for a worker to join the scheduler at {address} (up to {WORKER_WAIT_S} s)")
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_S)
    except TimeoutError:
        raise InputError(f"--cluster {address}: the scheduler has no worker, and none joined in {WORKER_WAIT_S} s: "
                         f"start one (dask worker {address})") from None
