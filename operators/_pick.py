"""The surface point under the mouse in a 3D viewport (for operators that take a clicked point)."""


def surface_under_mouse(context, event):
    """(in_viewport, location): location None when nothing is under the mouse; in_viewport False when the
    operator was not started from a 3D viewport (then its own location property is used)."""
    from bpy_extras import view3d_utils

    region, rv3d = context.region, context.region_data
    if region is None or rv3d is None or not context.area or context.area.type != "VIEW_3D":
        return False, None
    coord = (event.mouse_region_x, event.mouse_region_y)
    origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, coord)
    direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, coord)
    hit, location, *_ = context.scene.ray_cast(context.evaluated_depsgraph_get(), origin, direction)
    return True, (location if hit else None)


def take_mouse_location(operator, context, event) -> bool:
    """Set operator.location to the surface under the mouse; False (with an ERROR report) when the
    operator was started in a viewport with nothing under the mouse. Outside a viewport the
    operator keeps the location it was given."""
    in_viewport, location = surface_under_mouse(context, event)
    if in_viewport and location is None:
        operator.report({"ERROR"}, "No surface under the mouse")
        return False
    if location is not None:
        operator.location = location
    return True
