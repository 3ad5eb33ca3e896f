"""The scene's `running` flag (a bake or survey job under way greys out the panels that would
start another): a file saved while a job ran, or a job that crashed without ending, leaves it
set. No job survives loading a file, so loading clears it; clear_running() is also the panel's
reset for a crash in this session."""

import bpy
from bpy.app.handlers import persistent


def clear_running() -> int:
    """Clear the flag on every scene; returns how many had it set."""
    cleared = 0
    for scene in bpy.data.scenes:
        settings = getattr(scene, "thermal", None)
        if settings is not None and settings.running:
            settings.running = False
            settings.progress = 0.0
            cleared += 1
    return cleared


@persistent
def _clear_on_load(*_):
    clear_running()


def register_handlers():
    if _clear_on_load not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(_clear_on_load)


def unregister_handlers():
    if _clear_on_load in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_clear_on_load)
