"""The command line: help, version, exit codes, and the same entry registered in Blender."""

import json
import os
import subprocess
import sys
import tomllib

import pytest
from conftest import ROOT, dataset

from thermal_twin.thermal_addon.app.cli import main


def _version():
    return tomllib.loads((ROOT / "blender_manifest.toml").read_text())["version"]


def run_module(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "thermal_addon", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def test_help_and_version_as_a_module():
    out = run_module("--help")
    assert out.returncode == 0 and "bake" in out.stdout and "check" in out.stdout
    out = run_module("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"Thermal Twin {_version()}"


def test_bad_input_exits_2_and_names_the_file(tmp_path, capsys):
    survey = tmp_path / "survey.toml"
    survey.write_text('name = "x"\n[reconstruction]\ncolmap = "c"\ncolour = 3\n')
    assert main(["check", str(survey)]) == 2
    err = capsys.readouterr().err
    assert str(survey) in err and "line 4" in err and "reconstruction.colour" in err
    assert main(["check", str(tmp_path / "missing.toml")]) == 2
    assert main(["no-such-command"]) == 2


def test_info_on_the_real_castle(capsys):
    assert main(["info", str(dataset("colmap_sceaux_castle", "bin")), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["images"] == 11 and summary["points"] == 7862
    assert summary["mean_reprojection_error_px"] == pytest.approx(0.60434, abs=1e-4)


def test_failure_while_running_exits_1(monkeypatch, capsys):
    from thermal_twin.thermal_addon.app import cli

    def explode(args):
        raise RuntimeError("disk on fire")

    monkeypatch.setitem(cli._COMMANDS, "info", explode)
    assert main(["info", "x"]) == 1
    assert "disk on fire" in capsys.readouterr().err


@pytest.mark.blender
def test_cli_command_registered_in_blender(addon):
    import bpy  # noqa: F401  (the addon fixture registered everything)

    from thermal_twin.thermal_addon.app import cli
    from thermal_twin.thermal_addon.scene import registration

    assert registration.is_registered() and cli.blender_command_registered()
    # The bpy module has no -c dispatcher: call the registered function as Blender would.
    assert cli.blender_command(["--version"]) == 0


def test_check_lists_every_problem_at_once(tmp_path, capsys):
    import shutil

    survey = tmp_path / "facade"
    src = ROOT / "sample_scenes" / "facade"
    shutil.copytree(src / "colmap", survey / "colmap")
    shutil.copytree(src / "thermal", survey / "thermal")
    shutil.copy(src / "survey.toml", survey / "survey.toml")
    (survey / "mesh.obj").write_text("this is not a mesh\n")
    (survey / "probes.csv").write_text("x,y,z,temperature_c\n0,0,0,15\n")
    (survey / "thermal" / "IMG_0003_T.png").write_bytes(b"\x89PNG broken")
    (survey / "thermal" / "STRAY_T.png").write_bytes((src / "thermal" / "IMG_0000_T.png").read_bytes())
    assert main(["check", str(survey / "survey.toml"), "--json"]) == 2
    problems = json.loads(capsys.readouterr().out)["problems"]
    text = "\n".join(problems)
    assert "IMG_0003_T.png" in text and "STRAY_T.png" in text and "mesh.obj" in text and "probes.csv" in text
    assert len(problems) == 4
    assert main(["check", str(src / "survey.toml")]) == 0


OUR_LINES = (r"^(projectors|bake views): \d+/\d+, [\d.]+ s elapsed, ETA [\d.]+ s$", r"^outputs in \S+ \(\d+ s\)$",
             r"^warning: ", r"^note: ")


def test_the_facade_bake_prints_only_our_lines(tmp_path):
    """No Blender, Cycles, OBJ importer or glTF exporter line reaches the terminal by default."""
    import re

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    survey = ROOT / "sample_scenes/facade/survey_known_line.toml"
    out = subprocess.run([sys.executable, "-m", "thermal_addon", "bake", str(survey),
                          "--out", str(tmp_path / "out"), "--resolution", "128", "--no-cache"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = (out.stdout + out.stderr).splitlines()
    foreign = [ln for ln in lines if not any(re.match(p, ln) for p in OUR_LINES)]
    assert not foreign, foreign[:10]
    done = [int(ln.split(": ")[1].split("/")[0]) for ln in lines if ln.startswith("bake views: ")]
    # piped: a line per tenth of the 42 views (and one after any 10 s without a line), not one per view
    assert {5, 9, 13, 17, 21, 26, 30, 34, 38, 42} <= set(done) and done[-1] == 42 and len(done) < 16, done
    verbose = subprocess.run([sys.executable, "-m", "thermal_addon", "--verbose", "export", str(tmp_path / "out"),
                              "--format", "glb", "--out", str(tmp_path / "x.glb")],
                             cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert verbose.returncode == 0 and "glTF" in verbose.stdout + verbose.stderr  # --verbose lets it through


def test_progress_is_a_bar_on_a_terminal_and_lines_in_a_log(monkeypatch):
    import io

    from thermal_twin.thermal_addon.app.console import Console

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for stream, terminal in ((Terminal(), True), (io.StringIO(), False)):
        monkeypatch.setattr(sys, "stderr", stream)
        console = Console()
        for done in range(1, 6):
            console.progress("bake views", done, 5, done * 2.0)
        text = stream.getvalue()
        if terminal:
            assert text.count("\r") >= 2 and "[" + "#" * 30 + "] 5/5" in text and text.endswith("\n")
        else:
            assert text.splitlines() == [f"bake views: {k}/5, {2.0 * k:.1f} s elapsed, ETA {2.0 * (5 - k):.1f} s"
                                         for k in range(1, 6)]


def test_progress_in_a_log_is_a_line_per_tenth_or_ten_seconds_and_the_end(monkeypatch):
    """Piped, 1000 steps give the 10 lines of each tenth done (at 100, 200, ... 1000), plus a line
    after 10 s without one (2 and 4 of 100 below); a step whose tenths come fast prints no more."""
    import io

    from thermal_twin.thermal_addon.app import console as console_module

    clock = [0.0]
    monkeypatch.setattr(console_module.time, "monotonic", lambda: clock[0])
    stream = io.StringIO()
    monkeypatch.setattr(sys, "stderr", stream)
    console = console_module.Console()
    for done in range(1, 1001):
        clock[0] = done * 0.01  # 10 s in all: no pause of 10 s
        console.progress("bake views", done, 1000, clock[0])
    done_at = [int(ln.split(": ")[1].split("/")[0]) for ln in stream.getvalue().splitlines()]
    assert done_at == list(range(100, 1001, 100))
    stream.truncate(0)
    stream.seek(0)
    for done, t in ((1, 0.0), (2, 10.5), (3, 12.0), (4, 23.0), (12, 24.0), (100, 25.0)):  # slow steps
        clock[0] = t
        console.progress("held-out views", done, 100, t)
    lines = stream.getvalue().splitlines()
    assert [ln.split(", ")[0] for ln in lines] == ["held-out views: 2/100", "held-out views: 4/100",
                                                  "held-out views: 12/100", "held-out views: 100/100"]


@pytest.mark.blender
def test_a_run_ends_with_its_code_its_last_line_and_no_blender_folder_left(tmp_path):
    """The process skips Python's teardown (app/process_exit.py): its exit code is the command's,
    everything it printed arrives (the last line included, through a pipe), the twin's files are
    whole, and Blender's session folder in the temporary directory is gone, as after a normal exit;
    a refused survey still exits 2 with its message."""
    temp = tmp_path / "tmp"
    temp.mkdir()
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(temp))
    survey = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"
    out = subprocess.run([sys.executable, "-m", "thermal_addon", "bake", str(survey), "--out", str(tmp_path / "twin"),
                          "--resolution", "64", "--no-cache"], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.rstrip().splitlines()[-1].startswith("outputs in"), out.stdout[-500:]
    report = json.loads((tmp_path / "twin" / "report.json").read_text())
    assert report["resolution"] == 64 and len(report["views"]["used"]) == 8
    assert list(temp.iterdir()) == []  # no blender_* session folder left
    bad = tmp_path / "bad.toml"
    bad.write_text('[reconstruction]\ncolmap = "nowhere"\n')
    out = subprocess.run([sys.executable, "-m", "thermal_addon", "bake", str(bad), "--out", str(tmp_path / "x")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and str(bad) in out.stderr, out.stderr
    assert list(temp.iterdir()) == []
