"""Nothing lost, nothing silent (issue 30, part A): valid inputs that crashed, output folders that
held the survey's own files, outputs damaged behind the run key's back, runs that shared a folder,
and settings that only failed after the work was done.

Each test works on a private copy of the tiny pinhole survey (8 views, degrees C) and fails
without its fix.
"""

import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import ROOT

TINY = ROOT / "sample_scenes" / "tiny" / "pinhole"
MODEL = "colmap/sparse/0"


@pytest.fixture
def tiny(tmp_path):
    dst = tmp_path / "tiny"
    shutil.copytree(TINY, dst)
    return dst


def run(capsys, *argv):
    """The CLI in-process: (exit code, stdout, stderr)."""
    from thermal_twin.thermal_addon.app.cli import main

    capsys.readouterr()
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


def cli(*argv, timeout=300):
    """The CLI in a fresh process (nothing registered by the test session's add-on)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENCV_IO_ENABLE_OPENEXR="1")
    return subprocess.run([sys.executable, "-m", "thermal_addon", *map(str, argv)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def add_to(survey, table, text):
    """Insert lines at the top of a survey's [table]."""
    body = survey.read_text()
    assert f"[{table}]\n" in body
    survey.write_text(body.replace(f"[{table}]\n", f"[{table}]\n{text}\n", 1))


# --- 1. a point twin from the COLMAP sparse points, beside a mesh -----------------------------------


@pytest.mark.parametrize("engine", ["cameralight", "projection"])
def test_a_point_twin_of_the_sparse_points_bakes_in_a_fresh_process(tiny, tmp_path, engine):
    import pycolmap

    add_to(tiny / "survey.toml", "bake", 'target = "points"')
    out = tmp_path / "out"
    proc = cli("bake", tiny / "survey.toml", "--out", out, "--engine", engine)
    assert proc.returncode == 0, proc.stderr
    points = pycolmap.Reconstruction(str(tiny / MODEL)).num_points3D()
    assert f"point twin: {points} points from the COLMAP model's sparse points, 8 views" in proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["points"]["count"] == points
    assert (out / "thermal_twin.blend").stat().st_size > 10_000
