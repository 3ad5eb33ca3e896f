"""A command-line process runs numpy's OpenBLAS on one thread.

numpy hands any matrix product above a small size to OpenBLAS, which starts a thread per core
and, after each product, keeps those threads spinning (sched_yield) for a while before they
sleep. Thermal Twin's products are small ones over many rows (a view's 327,680 pixel rays turned
into the world, points moved into a camera: n x 3 by 3 x 3), which one thread does in 2-4 ms;
the parallel work is numba's loops, embree's rays and Cycles, and on a 2-core machine the
spinning threads took the cores from them. The facade's `thermal bake` at 2048^2 spent 5.8 s of
its CPU in the kernel with OpenBLAS's default and 3.1 s on one thread, and its wall time fell by
about a second (issue #36; a view's depth map, cast right after its rays' product, took 46 ms
instead of 33).

threadpoolctl sets it at run time, for numpy's (and scipy's) OpenBLAS only: pycolmap carries an
OpenBLAS of its own inside its module, which keeps its threads for `thermal init`'s bundle
adjustment. Only for a process that runs one job (`python -m thermal_addon`, a cluster worker):
a Blender session's numpy belongs to Blender and its other add-ons, and keeps its threads. A
thread count the user set (OPENBLAS_NUM_THREADS, OMP_NUM_THREADS) wins.
"""

from __future__ import annotations

import os

USER_SETTINGS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "GOTO_NUM_THREADS")


def serial_blas() -> bool:
    """numpy's BLAS on one thread for the rest of the process; False where the user set a thread
    count, threadpoolctl cannot be imported, or it finds no BLAS library loaded."""
    if any(name in os.environ for name in USER_SETTINGS):
        return False
    try:
        from threadpoolctl import threadpool_info, threadpool_limits
    except ImportError:
        return False
    import numpy  # noqa: F401 - loads OpenBLAS, which threadpoolctl finds among the loaded libraries

    if not any(lib["user_api"] == "blas" for lib in threadpool_info()):
        return False
    threadpool_limits(limits=1, user_api="blas")  # kept: the process is one job
    return True
