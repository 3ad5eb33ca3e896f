"""The command-line process reuses the memory it frees (base/process_memory.py), counted by the
kernel's own figure: getrusage's minor page faults, which do not depend on the machine's load."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# 8 arrays of 64 MB (above glibc's largest mmap threshold), each written through and freed: the
# faults of the whole loop, in 4 kB pages (one array is 16,384)
LOOP = """
import resource, sys
import numpy as np
sys.path.insert(0, {root!r})
import extension_package
from thermal_twin.thermal_addon.base.process_memory import keep_freed_memory
kept = keep_freed_memory() if {keep} else False
# numpy asks for transparent huge pages (2 MB a fault) where the system has them: off, so that a
# fault is a 4 kB page whatever the machine's setting
np.core.multiarray._set_madvise_hugepage(False)
a = np.ones(8 << 20); del a  # the heap grows once
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(8):
    a = np.ones(8 << 20)
    del a
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(keep: bool, env=None):
    out = subprocess.run([sys.executable, "-c", LOOP.format(root=str(ROOT), keep=keep)], capture_output=True,
                         text=True, check=True, env=env).stdout.split()
    return out[0] == "True", int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc: Linux only")
def test_freed_arrays_are_reused_not_faulted_in_again():
    page_count = (64 << 20) // 4096
    kept, faults = _faults(True)
    assert kept
    assert faults < 0.05 * page_count  # the same pages every time: none fresh
    _, faults = _faults(False)
    assert faults > 7.5 * page_count  # glibc's default: every array fresh from the kernel


def test_a_user_tuned_malloc_is_left_alone():
    import os

    env = dict(os.environ, GLIBC_TUNABLES="glibc.malloc.check=0")
    kept, _ = _faults(True, env)
    assert not kept
