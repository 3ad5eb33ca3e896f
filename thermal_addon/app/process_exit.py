"""How a one-job command-line process ends: without Python's teardown of every module and object.

After a bake the interpreter's finalization (every module torn down, millions of objects freed
one by one, Blender's data freed by its module's exit) took 0.45-0.9 s on the sample facade at
2048^2, 4-6 % of the whole run, to free memory the process gives back to the system anyway. The
command has written and closed every file by then (each atomically), so the process runs
Python's atexit functions (the libraries' own cleanups: dask, multiprocessing, tempfile), removes
Blender's session folder in the temporary directory (the one thing Blender's own exit leaves on
disk when skipped), flushes the standard streams and ends with os._exit.

Only `python -m thermal_addon` ends this way: the add-on in a Blender session, and the bpy module
used as a library, leave the interpreter to its owner.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys


def end_process(code: int):
    """Exit with `code` once the atexit functions ran and Blender's session folder is gone."""
    try:
        atexit._run_exitfuncs()  # noqa: SLF001 - the documented cleanups, without the teardown after them
        tempdir = getattr(getattr(sys.modules.get("bpy"), "app", None), "tempdir", "")  # "" without Blender
        if tempdir and os.path.basename(os.path.normpath(tempdir)).startswith("blender_"):
            shutil.rmtree(tempdir, ignore_errors=True)
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe: nothing more can be said on it
                pass
    finally:
        os._exit(code)
