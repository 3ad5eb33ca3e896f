"""`bake --cluster`: view shards on a two-worker Dask LocalCluster (each worker runs the bpy
module), fused into the same floats as a local run."""

import json

import numpy as np
import pytest
from conftest import ROOT

pytestmark = pytest.mark.blender
TINY = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"


def test_two_worker_local_cluster_matches_a_local_run(blender, tmp_path):
    from distributed import LocalCluster

    from thermal_twin.thermal_addon.app.cli import main
    from thermal_twin.thermal_addon.io.outputs import read_exr

    assert main(["bake", str(TINY), "--out", str(tmp_path / "local"), "--resolution", "256", "--no-cache"]) == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        code = main(["bake", str(TINY), "--out", str(tmp_path / "farm"), "--resolution", "256",
                     "--cluster", cluster.scheduler_address, "--shard-size", "3"])
        workers = len(cluster.scheduler_info["workers"])
    assert code == 0 and workers == 2
    report = json.loads((tmp_path / "farm" / "report.json").read_text())
    assert report["cache"]["views_from_cache"] == 8 and report["cache"]["views_baked"] == 0
    assert sorted(p.name for p in (tmp_path / "farm" / "shards").iterdir()) == ["0000", "0001", "0002"]
    for name in ("temperature.exr", "views.exr", "std.exr"):
        a = read_exr(tmp_path / "farm" / name).view(np.uint32)
        b = read_exr(tmp_path / "local" / name).view(np.uint32)
        assert np.array_equal(a, b), name


def test_unreachable_scheduler_is_bad_input(blender, tmp_path):
    from thermal_twin.thermal_addon.app.cli import main

    assert main(["bake", str(TINY), "--out", str(tmp_path / "x"), "--cluster", "tcp://127.0.0.1:9",
                 "--resolution", "64"]) == 2
