"""The empty Blender file a headless run starts from, with what the scene layer needs registered.

The command line (and the bpy module used as a library) runs without the extension's register():
every app-layer run that makes a scene starts here, so the scene's PropertyGroups are there for
whatever scene code the run reaches (markers, components, review), not only for some paths.
"""

from contextlib import contextmanager

from ..base.compiled import kernels_loading


@contextmanager
def blender_then_kernels():
    """bpy imported on this thread, then numba's load on a thread of its own while the block runs
    (base.compiled.kernels_loading). bpy comes first because importing it runs the static
    initialisers of Blender's USD libraries under the dynamic loader's lock, and they let go of
    the GIL and take it back: a thread that imports a compiled module meanwhile (numba's scipy, with
    the GIL, waiting for the loader's lock) deadlocks both. Seen as one `bake-request` shard in
    about five hanging for good on a Dask cluster, and CI held until its limit."""
    import bpy  # noqa: F401 - loaded whole before any other thread imports

    with kernels_loading():
        yield


def empty_file():
    import bpy

    from ..scene.registration import ensure_registered

    ensure_registered()
    bpy.ops.wm.read_homefile(use_empty=True)
