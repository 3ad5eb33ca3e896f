"""Tools that compute in the reconstruction's frame refuse a scene placed in its CRS, and say so."""


def reconstruction_frame(cls, context) -> bool:
    """poll() helper: False, with the reason in the tooltip, when the scene is placed in its CRS."""
    from ..thermal_addon.scene.georeference import NOT_IN_RECONSTRUCTION, placed

    if placed(context.scene):
        cls.poll_message_set(NOT_IN_RECONSTRUCTION)
        return False
    return True
