"""`bake --cluster`: view shards on a Dask cluster started the way a user starts one (a `dask
scheduler` and two `dask worker` processes of one thread each), fused into the same floats as a
local run.

Every process of the cluster, and the client's `python -m thermal_addon bake --cluster`, is a
process of its own with a deadline: the test process (bpy loaded, numba's threads running) shares
no event loop or worker process with Dask, and a cluster that stalls fails the test with what its
processes printed instead of holding the suite until CI's limit."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT

pytestmark = pytest.mark.blender
TINY = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"
DEADLINE = 300  # seconds for any one step; the whole cluster bake of the tiny survey takes about 30


def _start(args, log):
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def _logs(folder) -> str:
    return "\n".join(f"--- {p.name}\n" + p.read_text(errors="replace")[-3000:] for p in sorted(folder.glob("*.log")))


def _scheduler_address(scheduler_file, scheduler, folder) -> str:
    started = time.monotonic()
    while not scheduler_file.exists():
        assert scheduler.poll() is None, f"dask scheduler exited {scheduler.returncode}\n{_logs(folder)}"
        assert time.monotonic() - started < DEADLINE, f"no scheduler after {DEADLINE} s\n{_logs(folder)}"
        time.sleep(0.2)
    while True:  # written by the scheduler as it starts: read once it is whole
        try:
            return json.loads(scheduler_file.read_text())["address"]
        except (ValueError, KeyError):
            assert time.monotonic() - started < DEADLINE, _logs(folder)
            time.sleep(0.2)


def test_two_worker_cluster_matches_a_local_run(blender, tmp_path):
    from distributed import Client

    from thermal_twin.thermal_addon.app.cli import main
    from thermal_twin.thermal_addon.io.outputs import read_exr

    assert main(["bake", str(TINY), "--out", str(tmp_path / "local"), "--resolution", "256", "--no-cache"]) == 0
    logs = tmp_path / "logs"
    logs.mkdir()
    scheduler_file = tmp_path / "scheduler.json"
    processes = []
    try:
        with open(logs / "scheduler.log", "w") as log:
            processes.append(_start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                                     "--no-dashboard", "--scheduler-file", str(scheduler_file)], log))
        address = _scheduler_address(scheduler_file, processes[0], logs)
        for k in range(2):  # two machines' workers, one thread each
            with open(logs / f"worker{k}.log", "w") as log:
                processes.append(_start(["distributed.cli.dask_worker", "--scheduler-file", str(scheduler_file),
                                         "--nthreads", "1", "--no-dashboard", "--death-timeout", "60",
                                         "--local-directory", str(tmp_path / f"worker{k}")], log))
        with Client(address, timeout="60s") as client:
            try:
                client.wait_for_workers(2, timeout=DEADLINE)
            except TimeoutError:
                pytest.fail(f"2 workers did not join in {DEADLINE} s\n{_logs(logs)}")
            workers = len(client.scheduler_info()["workers"])
        try:
            farm = subprocess.run([sys.executable, "-m", "thermal_addon", "bake", str(TINY), "--out",
                                   str(tmp_path / "farm"), "--resolution", "256", "--cluster", address,
                                   "--shard-size", "3"], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                                  stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=DEADLINE)
        except subprocess.TimeoutExpired as exc:
            pytest.fail(f"bake --cluster still running after {DEADLINE} s: {exc.stdout}\n{exc.stderr}\n{_logs(logs)}")
    finally:
        for p in reversed(processes):
            p.terminate()
        for p in processes:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    assert farm.returncode == 0, f"{farm.stdout}\n{farm.stderr}\n{_logs(logs)}"
    assert workers == 2
    assert farm.stderr.count(" done, ") == 3, farm.stderr  # each shard said on stderr as it finished
    report = json.loads((tmp_path / "farm" / "report.json").read_text())
    assert report["cache"]["views_from_cache"] == 8 and report["cache"]["views_baked"] == 0
    assert report["cluster"]["shards"] == 3 and report["cluster"]["address"] == address
    assert sorted(p.name for p in (tmp_path / "farm" / "shards").iterdir()) == ["0000", "0001", "0002"]
    for name in ("temperature.exr", "views.exr", "std.exr"):
        a = read_exr(tmp_path / "farm" / name).view(np.uint32)
        b = read_exr(tmp_path / "local" / name).view(np.uint32)
        assert np.array_equal(a, b), name


def test_unreachable_scheduler_is_bad_input(blender, tmp_path):
    from thermal_twin.thermal_addon.app.cli import main

    assert main(["bake", str(TINY), "--out", str(tmp_path / "x"), "--cluster", "tcp://127.0.0.1:9",
                 "--resolution", "64"]) == 2
