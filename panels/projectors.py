import bpy

from ..thermal_addon.camera.models import MODELS
from ..thermal_addon.scene.active import active_projector
from ._base import ThermalPanel, has_projectors


class VIEW3D_PT_thermal_projectors(ThermalPanel, bpy.types.Panel):
    """The active projector's camera model and rig, editable live (the projection follows)."""

    bl_label = "Projectors"
    bl_idname = "VIEW3D_PT_thermal_projectors"

    @classmethod
    def poll(cls, context):
        return has_projectors(context)

    def draw(self, context):
        from ..thermal_addon.scene.projectors import projectors

        layout = self.layout
        settings = context.scene.thermal
        layout.label(text=f"{len(projectors(context.scene))} projectors")
        row = layout.row(align=True)
        row.prop(settings, "projector_review")
        sub = row.row(align=True)
        sub.prop(settings, "display_min")
        sub.prop(settings, "display_max")
        row = layout.row(align=True)
        row.operator("thermal.solo_projector", text="Solo", icon="SOLO_ON").all_on = False
        row.operator("thermal.solo_projector", text="All On", icon="SOLO_OFF").all_on = True
        obj = active_projector(context)
        if obj is None:
            layout.label(text="Select a projector to edit its camera", icon="INFO")
            return
        props = obj.data.thermal
        box = layout.box()
        box.label(text=obj.name, icon="LIGHT_SPOT")
        box.prop(props, "opacity")
        if props.offset:
            box.label(text=f"Harmonisation offset {props.offset:+.3f} (removed before fusion)", icon="MOD_OFFSET")
        cam = props.camera
        box.prop(cam, "model")
        row = box.row(align=True)
        row.prop(cam, "width")
        row.prop(cam, "height")
        col = box.column(align=True)
        for i, name in enumerate(MODELS[cam.model].params_info):
            col.prop(cam, "params", index=i, text=name)
        rig = layout.box()
        rig.label(text="Pose relative to its RGB camera" if obj.parent else "Pose", icon="OBJECT_ORIGIN")
        rig.prop(obj, "location")
        rig.prop(obj, "rotation_euler")
        col = rig.column(align=True)
        col.operator("thermal.apply_rig_to_all", icon="LINKED")
        col.operator("thermal.write_camera_rig", icon="FILE_TICK")


classes = (VIEW3D_PT_thermal_projectors,)
