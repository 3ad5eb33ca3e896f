"""The active object, when it is of the kind an operator or panel works on (else None)."""


def active_mesh(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "MESH" else None


def active_projector(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "LIGHT" and obj.data.thermal.is_projector else None


def active_thermal_camera(context):
    """An imported COLMAP camera (it carries the image it took)."""
    obj = context.active_object
    return obj if obj is not None and obj.type == "CAMERA" and obj.data.thermal.image_name else None
