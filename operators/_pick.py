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


def point_under_mouse(context, event, obj, radius_px: float = 8.0):
    """(in_viewport, location) of the vertex of obj (a point twin: vertices drawn as points, which
    ray casts do not hit) nearest the mouse within radius_px, the nearest to the eye among ties."""
    import numpy as np

    region, rv3d = context.region, context.region_data
    if region is None or rv3d is None or not context.area or context.area.type != "VIEW_3D":
        return False, None
    n = len(obj.data.vertices)
    co = np.empty(n * 3, np.float32)
    obj.data.vertices.foreach_get("co", co)
    m = np.array(obj.matrix_world)
    world = co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    clip = np.c_[world, np.ones(n)] @ np.array(rv3d.perspective_matrix).T
    front = clip[:, 3] > 1e-9
    xy = np.full((n, 2), np.inf)
    xy[front] = (clip[front, :2] / clip[front, 3:4] * 0.5 + 0.5) * (region.width, region.height)
    d = np.hypot(xy[:, 0] - event.mouse_region_x, xy[:, 1] - event.mouse_region_y)
    near = np.flatnonzero(d <= radius_px)
    if not near.size:
        return True, None
    return True, tuple(world[near[np.argmin(clip[near, 3])]])


def take_mouse_location(operator, context, event) -> bool:
    """Set operator.location to the surface under the mouse; False (with an ERROR report) when the
    operator was started in a viewport with nothing under the mouse. Outside a viewport the
    operator keeps the location it was given."""
    obj = context.active_object
    if obj is not None and obj.get("thermal_point_twin"):
        in_viewport, location = point_under_mouse(context, event, obj)
    else:
        in_viewport, location = surface_under_mouse(context, event)
    if in_viewport and location is None:
        operator.report({"ERROR"}, "No surface under the mouse")
        return False
    if location is not None:
        operator.location = location
    return True
