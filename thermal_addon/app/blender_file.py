"""The empty Blender file a headless run starts from, with what the scene layer needs registered.

The command line (and the bpy module used as a library) runs without the extension's register():
every app-layer run that makes a scene starts here, so the scene's PropertyGroups are there for
whatever scene code the run reaches (markers, components, review), not only for some paths.
"""


def empty_file():
    import bpy

    from ..scene.registration import ensure_registered

    ensure_registered()
    bpy.ops.wm.read_homefile(use_empty=True)
