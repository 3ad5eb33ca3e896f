"""Selection helpers: Blender operators act on the selection, so jobs set it and put it back."""

import bpy

_FIRST = object()


def select_only(objects, active=_FIRST):
    """Select exactly `objects` and make `active` (default: the first of them; None is allowed)
    the active object."""
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(False)
    for o in objects:
        o.select_set(True)
    if active is _FIRST:
        active = objects[0] if objects else None
    view_layer.objects.active = active
