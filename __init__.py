"""Thermal Twin: thermal digital twins from COLMAP surveys and thermal images, in Blender.

Blender loads this package as `bl_ext.<repository>.thermal_twin`; imports inside it are relative.
The library (`thermal_addon/`) holds all logic; operators and panels are thin front doors. The
`thermal` command line command (`blender -b -c thermal ...`) is registered here too.
"""


def register():
    from . import operators, panels
    from .thermal_addon.app import cli
    from .thermal_addon.scene import registration

    registration.register()
    operators.register()
    panels.register()
    cli.register_blender_command()


def unregister():
    from . import operators, panels
    from .thermal_addon.app import cli
    from .thermal_addon.scene import registration

    cli.unregister_blender_command()
    panels.unregister()
    operators.unregister()
    registration.unregister()
