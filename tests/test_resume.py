"""Resumable and shardable bakes: a SIGKILL mid-bake resumes without redoing finished views and
without a corrupt output; shards baked apart fuse into the very floats of one run."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT

pytestmark = pytest.mark.blender
FACADE = ROOT / "sample_scenes" / "facade" / "survey_known_line.toml"
TINY = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"
FLAGS = ["--resolution", "256"]


def _bake(survey, out, *extra):
    from thermal_twin.thermal_addon.app.cli import main

    return main(["bake", str(survey), "--out", str(out), *FLAGS, *extra])


def _bits(path):
    from thermal_twin.thermal_addon.io.outputs import read_exr

    return read_exr(path).view(np.uint32)  # bit for bit, NaNs included


def _same_outputs(a, b):
    for name in ("temperature.exr", "views.exr", "std.exr"):
        assert np.array_equal(_bits(a / name), _bits(b / name)), name


@pytest.fixture(scope="module")
def tiny_reference(addon, tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_ref") / "out"
    assert _bake(TINY, out, "--no-cache") == 0
    assert not (out / "cache").exists()
    return out


def test_shards_fuse_into_the_same_floats_as_one_run(blender, tiny_reference, tmp_path):
    from thermal_twin.thermal_addon.app.cli import main

    assert _bake(TINY, tmp_path / "a", "--views", "0:3") == 0
    assert _bake(TINY, tmp_path / "b", "--views", "3:8") == 0
    assert len(list((tmp_path / "a" / "cache").glob("*.npz"))) == 3
    assert main(["fuse", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "c")]) == 0
    report = json.loads((tmp_path / "c" / "report.json").read_text())
    assert report["cache"]["views_from_cache"] == 8 and report["cache"]["views_baked"] == 0
    assert all(v["cached"] for v in report["views"]["used"])
    _same_outputs(tmp_path / "c", tiny_reference)
    # a missing shard is bad input, not a silent local bake
    assert main(["fuse", str(tmp_path / "a"), "--out", str(tmp_path / "d")]) == 2
    assert not (tmp_path / "d" / "temperature.exr").exists()


def test_shards_of_other_settings_are_refused(blender, tmp_path, capsys):
    from thermal_twin.thermal_addon.app.cli import main

    assert _bake(TINY, tmp_path / "a", "--views", "0:4") == 0
    assert main(["bake", str(TINY), "--out", str(tmp_path / "b"), "--resolution", "128", "--views", "4:8"]) == 0
    capsys.readouterr()
    assert main(["fuse", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "c")]) == 2
    said = capsys.readouterr().err
    assert f"{tmp_path / 'b'}: baked with other settings (resolution) or another mesh than {tmp_path / 'a'}" in said
    assert not (tmp_path / "c").exists()  # refused before a view is gathered


def test_shards_of_two_surveys_or_one_shard_twice_are_refused(blender, tmp_path, capsys):
    """The fisheye and the pinhole tiny surveys share their mesh and settings: fused together, the
    second survey's views were left out of the twin without a word."""
    from thermal_twin.thermal_addon.app.cli import main

    fisheye = ROOT / "sample_scenes" / "tiny" / "fisheye" / "survey.toml"
    assert _bake(TINY, tmp_path / "a", "--views", "0:8", "--cache-only") == 0
    assert _bake(fisheye, tmp_path / "f", "--views", "0:4", "--cache-only") == 0
    capsys.readouterr()
    assert main(["fuse", str(tmp_path / "a"), str(tmp_path / "f"), "--out", str(tmp_path / "c")]) == 2
    said = capsys.readouterr().err
    assert f"{tmp_path / 'f'}: baked from the survey {fisheye}" in said and "one survey" in said
    assert main(["fuse", str(tmp_path / "a"), str(tmp_path / "a"), "--out", str(tmp_path / "c")]) == 2
    assert "given twice" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_sigkill_mid_bake_then_resume(blender, tmp_path):
    """A real SIGKILL while views are being baked; the rerun takes the finished views from the cache
    and ends with the outputs of an uninterrupted run."""
    out = tmp_path / "killed"
    env = {**os.environ, "OPENCV_IO_ENABLE_OPENEXR": "1"}
    cmd = [sys.executable, "-m", "thermal_addon", "bake", str(FACADE), "--out", str(out), *FLAGS,
           "--views", "0:14"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cache = out / "cache"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and len(list(cache.glob("*.npz"))) < 4:
        time.sleep(0.02)
    assert proc.poll() is None, "the bake finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = sorted(cache.glob("*.npz"))
    assert 4 <= len(done) < 14
    assert not (out / "temperature.exr").exists() and not (out / "report.json").exists()
    for f in done:  # every cached view is whole (atomic writes)
        with np.load(f) as z:
            assert {"idx", "value", "weight", "cos", "seen", "record"} <= set(z.files)
    assert _bake(FACADE, out, "--views", "0:14") == 0
    report = json.loads((out / "report.json").read_text())
    assert report["cache"]["views_from_cache"] == len(done)
    assert report["cache"]["views_baked"] == 14 - len(done)
    assert not list(cache.glob(".*.tmp*"))
    reference = tmp_path / "reference"
    assert _bake(FACADE, reference, "--views", "0:14", "--no-cache") == 0
    _same_outputs(out, reference)
