"""Registration of what the scene layer needs: PropertyGroups and the `thermal` CLI command.

The extension's register() calls register(); the CLI calls ensure_registered(), because
`blender -b -c thermal` and `python -m thermal_addon` run without the extension's register().
"""

import bpy

from . import properties

_state = {"registered": False, "cli": None}


def _cli(argv):
    from ..cli import main

    return main(list(argv))


def register():
    if _state["registered"]:
        return
    properties.register()
    if hasattr(bpy.utils, "register_cli_command"):
        _state["cli"] = bpy.utils.register_cli_command("thermal", _cli)
    _state["registered"] = True


def unregister():
    if not _state["registered"]:
        return
    if _state["cli"] is not None:
        bpy.utils.unregister_cli_command(_state["cli"])
        _state["cli"] = None
    properties.unregister()
    _state["registered"] = False


def ensure_registered():
    """For headless entry points: register unless the extension (or a previous call) already did."""
    if not _state["registered"] and not hasattr(bpy.types.Scene, "thermal"):
        register()


def is_registered() -> bool:
    return _state["registered"]
