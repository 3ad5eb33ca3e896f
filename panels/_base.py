"""Shared panel settings: the "Thermal" tab of the 3D viewport sidebar."""


class ThermalPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Thermal"


def active_projector(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "LIGHT" and obj.data.thermal.is_projector else None


def has_projectors(context) -> bool:
    from ..thermal_addon.scene.projectors import projectors

    return bool(projectors(context.scene))
