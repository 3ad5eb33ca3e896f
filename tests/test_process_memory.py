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
                         text=True, check=True, env=env, timeout=300).stdout.split()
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


# cyclic garbage made in a loop, never collected by hand: how many of its objects are still alive
CYCLES = """
import gc, sys, weakref
sys.path.insert(0, {root!r})
import extension_package
from thermal_twin.thermal_addon.base.process_memory import GC_THRESHOLDS, fewer_collections
if {fewer}:
    fewer_collections()
class Node:
    pass
alive = []
for i in range(200_000):
    a, b = Node(), Node()
    a.other, b.other = b, a  # a cycle: reference counting never frees it
    if i % 100 == 0:
        alive.append(weakref.ref(a))
print(gc.get_threshold() == GC_THRESHOLDS, sum(r() is not None for r in alive), len(alive))
"""


@pytest.mark.parametrize("fewer", [True, False])
def test_cycles_are_still_collected_with_fewer_collections(fewer):
    """The one-job process's thresholds (fewer_collections) still free cyclic garbage as it is
    made: of 200,000 cycles, the ones still alive at the end are no more than the young
    generation's few batches, as with the default."""
    out = subprocess.run([sys.executable, "-c", CYCLES.format(root=str(ROOT), fewer=fewer)], capture_output=True,
                         text=True, check=True, timeout=300).stdout.split()
    assert (out[0] == "True") == fewer
    alive, made = int(out[1]), int(out[2])
    assert made == 2000
    assert alive < 0.1 * made  # 200,000 cycles x 2 objects: the thresholds' 20,000 x 50 reach them
