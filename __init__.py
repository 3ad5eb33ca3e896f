"""Thermal Twin: thermal digital twins from COLMAP surveys and thermal images, in Blender.

Blender loads this package as `bl_ext.<repository>.thermal_twin`; imports inside it are relative.
The library (`thermal_addon/`) holds all logic; operators and panels are thin front doors.
"""


def register():
    from . import operators, panels
    from .thermal_addon.scene import registration

    registration.register()
    operators.register()
    panels.register()


def unregister():
    from . import operators, panels
    from .thermal_addon.scene import registration

    panels.unregister()
    operators.unregister()
    registration.unregister()
