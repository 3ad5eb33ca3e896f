"""Registration of what the scene layer needs: its PropertyGroups, the sequence twin's handlers and
the handlers that pack generated images before a save and clear a stale `running` flag on load.

The extension's register() calls register(); headless entry points (the CLI, the bpy module)
call ensure_registered(), because they run without the extension's register().
"""

import bpy

from . import job_state, kept_images, properties, sequence_view

_state = {"registered": False}


def register():
    if _state["registered"]:
        return
    properties.register()
    sequence_view.register_handlers()
    kept_images.register_handlers()
    job_state.register_handlers()
    _state["registered"] = True


def unregister():
    if not _state["registered"]:
        return
    job_state.unregister_handlers()
    kept_images.unregister_handlers()
    sequence_view.unregister_handlers()
    properties.unregister()
    _state["registered"] = False


def ensure_registered():
    """For headless entry points: register unless the extension (or a previous call) already did."""
    if not _state["registered"] and not hasattr(bpy.types.Scene, "thermal"):
        register()


def is_registered() -> bool:
    return _state["registered"]
