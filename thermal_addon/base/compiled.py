"""Whether this process has the compiled per-texel loops (kernels.py, numba): the projection engine
and fusion use them where numba imports, and their numpy passes (the same numbers) where not."""

from __future__ import annotations

import threading
from contextlib import contextmanager
from functools import lru_cache

import numpy as np

# numba's default thread pool (workqueue) takes one parallel call at a time: every call holds this
KERNEL_LOCK = threading.Lock()


@lru_cache(maxsize=1)
def compiled_kernels():
    """The kernels module, or None where numba cannot be imported or cannot compile and run a
    parallel loop here (llvmlite without a JIT for this CPU, no threading layer): then the numpy
    passes run instead of the first bake failing inside numba."""
    try:
        from . import kernels

        out = np.zeros(4, np.int64)
        with KERNEL_LOCK:
            kernels.probe(out)
        if out.tolist() != [0, 1, 2, 3]:
            return None
    except Exception:  # noqa: BLE001 - numba's failures have no common type; any of them means numpy
        return None
    return kernels


def kernels_in_use() -> str:
    """What runs the per-texel loops here: "numba <version>" or "numpy"."""
    kernels = compiled_kernels()
    return f"numba {kernels.numba.__version__}" if kernels is not None else "numpy"


@contextmanager
def kernels_loading():
    """compiled_kernels() on a thread of its own while the block runs (and waited for when it
    ends, so no import is left half done): numba's import and its cached loops' first load
    (1-1.5 s, held by the GIL) overlap what the block does without the GIL, Blender's operators
    (its home file, the mesh import) and pycolmap's and embree's compiled code. Enter it only once
    bpy is imported (app.blender_file.blender_then_kernels says why: the two imports at once can
    deadlock)."""
    thread = threading.Thread(target=compiled_kernels, name="numba load", daemon=True)
    thread.start()
    try:
        yield
    finally:
        thread.join()
