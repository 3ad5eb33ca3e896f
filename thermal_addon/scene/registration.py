"""Registration of what the scene layer needs: its PropertyGroups.

The extension's register() calls register(); headless entry points (the CLI, the bpy module)
call ensure_registered(), because they run without the extension's register().
"""

import bpy

from . import properties

_state = {"registered": False}


def register():
    if _state["registered"]:
        return
    properties.register()
    _state["registered"] = True


def unregister():
    if not _state["registered"]:
        return
    properties.unregister()
    _state["registered"] = False


def ensure_registered():
    """For headless entry points: register unless the extension (or a previous call) already did."""
    if not _state["registered"] and not hasattr(bpy.types.Scene, "thermal"):
        register()


def is_registered() -> bool:
    return _state["registered"]
