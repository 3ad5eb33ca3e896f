"""Panels of the 3D viewport sidebar tab "Thermal"."""

import bpy

from . import bake, calibration, components, projectors, review, sequence, survey

_modules = (survey, projectors, calibration, bake, components, review, sequence)
classes = tuple(cls for module in _modules for cls in module.classes)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
