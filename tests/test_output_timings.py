"""The twin's outputs: what each costs in report.json, and the texture files written beside the
Blender work (on a thread) still fail the run loudly when they cannot be written."""

import json

import numpy as np
import pytest
from conftest import ROOT

pytestmark = pytest.mark.blender
TINY = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"


def _bake(out):
    from thermal_twin.thermal_addon.app.cli import main

    return main(["bake", str(TINY), "--out", str(out), "--resolution", "128", "--no-cache"])


def test_report_says_what_each_output_cost(blender, tmp_path):
    from thermal_twin.thermal_addon.io.outputs import read_exr

    assert _bake(tmp_path / "twin") == 0
    report = json.loads((tmp_path / "twin" / "report.json").read_text())
    seconds = report["timings"]["outputs"]
    for name in ("temperature.exr", "views.exr", "std.exr", "statistics and anomalies", "preview.png", "twin.glb",
                 "waiting for the statistics", "components.csv, report.html, inspection.ifc", "thermal_twin.blend",
                 "projectors/"):
        assert name in seconds and seconds[name] >= 0.0, name
    # the files written on the thread are whole and readable
    views = read_exr(tmp_path / "twin" / "views.exr")
    assert views.shape == (128, 128)
    assert 1 <= views.max() <= len(report["views"]["used"]) == 8
    assert np.isfinite(read_exr(tmp_path / "twin" / "temperature.exr")).sum() > 0


def test_a_texture_that_cannot_be_written_fails_the_run(blender, tmp_path, monkeypatch):
    import cv2

    real = cv2.imwrite

    def refuse_std(path, *args):
        return False if "std" in str(path) else real(path, *args)

    monkeypatch.setattr(cv2, "imwrite", refuse_std)
    assert _bake(tmp_path / "twin") == 1  # failed while running, not a silent twin without std.exr
    assert not (tmp_path / "twin" / "report.json").exists()
    assert not (tmp_path / "twin" / "std.exr").exists()


def test_statistics_that_fail_on_their_thread_fail_the_run(blender, tmp_path, monkeypatch):
    """The statistics run beside the preview and the GLB: their failure is the run's, with no
    report.json and no twin left in the folder, as when they ran in line."""
    from thermal_twin.thermal_addon.inspection import summary

    def broken(*args, **kwargs):
        raise RuntimeError("the statistics broke")

    monkeypatch.setattr(summary, "find_anomalies", broken)
    assert _bake(tmp_path / "twin") == 1
    assert not (tmp_path / "twin" / "report.json").exists()
    assert not (tmp_path / "twin" / "temperature.exr").exists()
