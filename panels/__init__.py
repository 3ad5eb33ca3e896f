"""Panels of the 3D viewport sidebar tab "Thermal", and the "Thermal Twin" menu of the 3D View header."""

import bpy

from . import bake, calibration, components, menu, projectors, review, sequence, survey

_modules = (survey, projectors, calibration, bake, components, review, sequence, menu)
classes = tuple(cls for module in _modules for cls in module.classes)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.VIEW3D_MT_editor_menus.append(menu.draw_header)


def unregister():
    bpy.types.VIEW3D_MT_editor_menus.remove(menu.draw_header)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
