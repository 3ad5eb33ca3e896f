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


def _stop(processes):
    for p in reversed(processes):
        p.terminate()
    for p in processes:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _scheduler(folder, processes):
    """A `dask scheduler` on a free port of 127.0.0.1, added to processes; its address."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "scheduler.log", "w") as log:
        processes.append(_start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                                 "--no-dashboard", "--scheduler-file", str(folder / "scheduler.json")], log))
    return _scheduler_address(folder / "scheduler.json", processes[-1], folder)


def _cli(*args, patch=""):
    """`python -m thermal_addon ARGS` in a process of its own with a deadline; patch: Python run
    first in that process (a module's constant made shorter)."""
    code = f"import sys\n{patch}\nfrom thermal_addon.app.cli import main\nsys.exit(main(sys.argv[1:]))"
    command = [sys.executable, "-m", "thermal_addon"] if not patch else [sys.executable, "-c", code]
    try:
        return subprocess.run([*command, *map(str, args)], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                              stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=DEADLINE)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"{args} still running after {DEADLINE} s: {exc.stdout}\n{exc.stderr}")


def test_two_worker_cluster_matches_a_local_run_and_is_then_up_to_date(blender, tmp_path):
    from distributed import Client

    from thermal_twin.thermal_addon.app.cli import main
    from thermal_twin.thermal_addon.io.outputs import read_exr

    assert main(["bake", str(TINY), "--out", str(tmp_path / "local"), "--resolution", "256", "--no-cache"]) == 0
    logs = tmp_path / "logs"
    processes = []
    try:
        address = _scheduler(logs, processes)
        for k in range(2):  # two machines' workers, one thread each
            with open(logs / f"worker{k}.log", "w") as log:
                processes.append(_start(["distributed.cli.dask_worker", "--scheduler-file",
                                         str(logs / "scheduler.json"), "--nthreads", "1", "--no-dashboard",
                                         "--death-timeout", "60", "--local-directory", str(tmp_path / f"worker{k}")],
                                        log))
        with Client(address, timeout="60s") as client:
            try:
                client.wait_for_workers(2, timeout=DEADLINE)
            except TimeoutError:
                pytest.fail(f"2 workers did not join in {DEADLINE} s\n{_logs(logs)}")
            workers = len(client.scheduler_info()["workers"])
        farm = ["bake", TINY, "--out", tmp_path / "farm", "--resolution", "256", "--cluster", address]
        first = _cli(*farm, "--shard-size", "3")
        again = _cli(*farm, "--shard-size", "3")  # nothing changed: up to date before any shard runs
        forced = _cli(*farm, "--shard-size", "4", "--force")
        no_python = tmp_path / "no such python"
        bad = _cli("bake", TINY, "--out", tmp_path / "bad", "--resolution", "256", "--cluster", address,
                   "--worker-python", no_python)
    finally:
        _stop(processes)
    assert first.returncode == 0, f"{first.stdout}\n{first.stderr}\n{_logs(logs)}"
    assert workers == 2
    assert first.stderr.count(" done, ") == 3, first.stderr  # each shard said on stderr as it finished
    assert again.returncode == 0 and "up to date" in again.stdout and " done, " not in again.stderr, again.stderr
    assert forced.returncode == 0 and forced.stderr.count(" done, ") == 2, forced.stderr
    assert bad.returncode == 2 and f"--worker-python {no_python}: a worker cannot run it" in bad.stderr, bad.stderr
    report = json.loads((tmp_path / "farm" / "report.json").read_text())
    assert report["cache"]["views_from_cache"] == 8 and report["cache"]["views_baked"] == 0
    assert report["cluster"] == {"address": address, "shards": 2, "worker_python": sys.executable}
    for name in ("temperature.exr", "views.exr", "std.exr"):
        a = read_exr(tmp_path / "farm" / name).view(np.uint32)
        b = read_exr(tmp_path / "local" / name).view(np.uint32)
        assert np.array_equal(a, b), name
    # the cluster's twin is the local bake's: a local bake into it has nothing to do
    assert main(["bake", str(TINY), "--out", str(tmp_path / "farm"), "--resolution", "256"]) == 0
    assert json.loads((tmp_path / "farm" / "report.json").read_text())["cluster"]["shards"] == 2


def test_a_scheduler_without_workers_is_bad_input_not_a_wait_for_good(tmp_path):
    processes = []
    try:
        address = _scheduler(tmp_path / "logs", processes)
        run = _cli("bake", TINY, "--out", tmp_path / "x", "--resolution", "64", "--cluster", address,
                   patch="import thermal_addon.app.cluster as c; c.WORKER_WAIT_S = 3")
    finally:
        _stop(processes)
    assert run.returncode == 2, run.stderr
    assert f"--cluster {address}: the scheduler has no worker, and none joined in 3 s" in run.stderr
    assert "Traceback" not in run.stderr


def test_a_port_that_never_answers_is_bad_input_not_a_wait_for_good(tmp_path):
    """Something listens there (the kernel completes the connection) and says nothing, as a web
    server does to Dask's handshake: Dask's own timeout held the client for good."""
    import socket

    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        run = _cli("bake", TINY, "--out", tmp_path / "x", "--resolution", "64", "--cluster", address,
                   patch="import thermal_addon.app.cluster as c; c.CONNECT_S = 3")
    assert run.returncode == 2, run.stderr
    assert f"--cluster {address}: no Dask scheduler answered there in 3 s" in run.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("address, said", [("garbage", "missing port number"),
                                           ("http://127.0.0.1:8786", "unknown address scheme"),
                                           ("", "needs the Dask scheduler's address")])
def test_a_malformed_address_is_bad_input(blender, tmp_path, capsys, address, said):
    from thermal_twin.thermal_addon.app.cli import main

    assert main(["bake", str(TINY), "--out", str(tmp_path / "x"), "--cluster", address, "--resolution", "64"]) == 2
    assert said in capsys.readouterr().err


@pytest.mark.parametrize("flags, said", [(["--shard-size", "3"], "--shard-size is for --cluster"),
                                         (["--worker-python", sys.executable], "--worker-python is for --cluster"),
                                         (["--no-cache", "--cache-only"], "--cache-only bakes the views into")])
def test_flags_that_would_do_nothing_are_bad_input(blender, tmp_path, capsys, flags, said):
    from thermal_twin.thermal_addon.app.cli import main

    assert main(["bake", str(TINY), "--out", str(tmp_path / "x"), "--resolution", "64", *flags]) == 2
    assert said in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_unreachable_scheduler_is_bad_input(blender, tmp_path):
    from thermal_twin.thermal_addon.app.cli import main

    assert main(["bake", str(TINY), "--out", str(tmp_path / "x"), "--cluster", "tcp://127.0.0.1:9",
                 "--resolution", "64"]) == 2
