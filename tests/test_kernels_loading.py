"""numba's load on a thread of its own while a bake starts (base.compiled.kernels_loading)."""

import threading

import pytest

from thermal_twin.thermal_addon.base import compiled
from thermal_twin.thermal_addon.base.errors import InputError


def _loaders():
    return [t for t in threading.enumerate() if t.name == "numba load"]


def test_the_kernels_are_loaded_by_the_thread_and_it_is_gone_after():
    compiled.compiled_kernels.cache_clear()
    with compiled.kernels_loading():
        pass  # the block itself never asks for the kernels
    assert compiled.compiled_kernels.cache_info().currsize == 1  # the thread's call is what filled it
    assert compiled.compiled_kernels() is not None and compiled.compiled_kernels().probe is not None
    assert not _loaders()


def test_a_failing_block_raises_its_own_error_and_leaves_no_thread():
    compiled.compiled_kernels.cache_clear()
    with pytest.raises(InputError, match="the survey's own problem"):
        with compiled.kernels_loading():
            raise InputError("the survey's own problem")
    assert not _loaders()
    assert compiled.compiled_kernels.cache_info().currsize == 1


LOADER_WATCH = """
import json, sys, threading
from thermal_addon.app.cli import main

starts = []
start = threading.Thread.start


def watched(self):  # whether Blender is loaded whole when numba's loader starts
    if self.name == "numba load":
        starts.append(getattr(sys.modules.get("bpy"), "app", None) is not None)
    start(self)


threading.Thread.start = watched
code = main(sys.argv[1:-1])
open(sys.argv[-1], "w").write(json.dumps({"code": code, "starts": starts}))
"""


@pytest.mark.parametrize("command", [["bake"], ["validate", "--holdout", "2"]])
def test_numba_loads_only_once_blender_is_loaded(tmp_path, command):
    """bpy's import runs USD's static initialisers under the dynamic loader's lock, and they let go
    of the GIL and take it back: a loader thread importing a compiled module meanwhile deadlocked
    a `bake-request` shard in about five. In a fresh process (the one a shard or a CLI run is),
    the thread starts only after bpy is imported whole."""
    import json
    import os
    import subprocess
    import sys

    from conftest import ROOT

    survey = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"
    result = tmp_path / "result.json"
    run = subprocess.run([sys.executable, "-c", LOADER_WATCH, *command, str(survey), "--out", str(tmp_path / "out"),
                          "--resolution", "64", str(result)], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert json.loads(result.read_text()) == {"code": 0, "starts": [True]}
