"""Shared panel settings: the "Thermal" tab of the 3D viewport sidebar."""


class ThermalPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Thermal"


def has_projectors(context) -> bool:
    from ..thermal_addon.scene.projectors import projectors

    return bool(projectors(context.scene))
