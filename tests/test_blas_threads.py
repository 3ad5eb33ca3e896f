"""The command line runs numpy's OpenBLAS on one thread (base/blas_threads.py), as threadpoolctl
reads it back from the loaded library; a thread count the user set is left as it is."""

import os
import subprocess
import sys

import pytest
from conftest import ROOT

# the command line's own entry (python -m thermal_addon), then what OpenBLAS says at the exit
CLI = """
import atexit, runpy, sys
from threadpoolctl import threadpool_info
atexit.register(lambda: print("BLAS", [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]))
sys.argv = ["thermal", "--help"]
runpy.run_module("thermal_addon", run_name="__main__")
"""

PLAIN = """
import numpy
from threadpoolctl import threadpool_info
print("BLAS", [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"])
"""


def _blas_threads(code, **env):
    environ = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env=dict(environ, **env), timeout=300).stdout
    line = [x for x in out.splitlines() if x.startswith("BLAS ")]
    assert line, out
    return eval(line[-1][5:])  # a list of ints, printed by the child


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: OpenBLAS has one thread anyway")
def test_the_command_line_runs_blas_on_one_thread():
    assert max(_blas_threads(PLAIN)) >= 2  # numpy's own default here: a thread per core
    assert _blas_threads(CLI) == [1]


def test_a_thread_count_the_user_set_wins():
    assert _blas_threads(CLI, OPENBLAS_NUM_THREADS="2") == [2]
