"""Selection helpers: Blender operators act on the selection, so jobs set it and put it back."""

import bpy

_FIRST = object()


def select_only(objects, active=_FIRST):
    """Select exactly `objects` and make `active` (default: the first of them; None is allowed)
    the active object."""
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        if o is not None:  # an object removed a moment ago is listed as None until the layer updates
            o.select_set(False)
    for o in objects:
        o.select_set(True)
    if active is _FIRST:
        active = objects[0] if objects else None
    view_layer.objects.active = active


def selected_objects(view_layer=None) -> list:
    """The selected objects of the view layer (objects removed a moment ago are skipped)."""
    view_layer = view_layer or bpy.context.view_layer
    return [o for o in view_layer.objects if o is not None and o.select_get()]
