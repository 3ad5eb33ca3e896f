"""The command-line process keeps the memory it frees, so a bake does not fault in fresh pages.

glibc's malloc hands every block above its mmap threshold (at most 32 MB) to the kernel with
mmap and gives it back with munmap when freed; the next array of that size is fresh memory again,
each of its 4 kB pages a minor fault the kernel zeroes. A bake allocates such arrays per view and
per output (the texel arrays at 2048^2 are 16 to 100 MB), so a third of its CPU time was the
kernel's (issue #36). With mmap off and the heap's top kept, freed blocks are reused from the heap,
already paged in: on the facade at 2048^2 (bench/faults.py --outputs) 451 k faults and 5.3 s of
kernel time became 145 k and 2.1 s, the user time the same.

Only for a process that runs one job and exits (`python -m thermal_addon`, a cluster worker): the
memory is not returned to the system until the process ends, which a long Blender session should
not do, so the add-on inside Blender leaves malloc as it is. A GLIBC_TUNABLES the user set wins.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_MAX = -4
KEEP_TOP = 2**31 - 1  # bytes of free heap top kept before trimming: mallopt takes an int


def keep_freed_memory() -> bool:
    """Tell glibc's malloc to serve large blocks from the heap and keep freed memory; False where
    the C library is not glibc (musl, macOS, Windows: nothing to do) or the user tuned malloc."""
    if "GLIBC_TUNABLES" in os.environ or os.name != "posix":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, KEEP_TOP))


# Python's cyclic collector, for a one-job process: a young-generation pass every 20,000 new
# container objects instead of every 700 (the default), the older ones at 50 and 100 of those
GC_THRESHOLDS = (20_000, 50, 100)


def fewer_collections():
    """The cyclic garbage collector run less often in a one-job process. A bake makes millions of
    small objects (numba's typing at load, Blender's RNA wrappers, the report's dicts) and
    frees nearly all of them by reference counting; with the default thresholds the collector
    walked the whole heap often enough to be 3 % of the facade's CPU at 2048^2 (perf: gc_collect_main
    and its visits), with these 6 % less CPU over six alternated runs. Cycles are still
    collected, so memory stays bounded over a 1,300-view flight."""
    import gc

    gc.set_threshold(*GC_THRESHOLDS)
