import bpy

from ..thermal_addon.scene.review import REVIEW_MATERIAL, REVIEW_MODIFIER
from ._base import ThermalPanel


class VIEW3D_PT_thermal_review(ThermalPanel, bpy.types.Panel):
    bl_label = "Review"
    bl_idname = "VIEW3D_PT_thermal_review"

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "MESH" and REVIEW_MODIFIER in obj.modifiers

    def draw(self, context):
        layout = self.layout
        mod = context.active_object.modifiers[REVIEW_MODIFIER]
        layout.prop(mod, "show_viewport", text="Show False Colour")
        layout.prop(context.scene.thermal, "colormap")
        mat = bpy.data.materials.get(REVIEW_MATERIAL)
        if mat is not None and mat.node_tree and "Range" in mat.node_tree.nodes:
            rng = mat.node_tree.nodes["Range"]
            col = layout.column(align=True)
            col.prop(rng.inputs["From Min"], "default_value", text="Min")
            col.prop(rng.inputs["From Max"], "default_value", text="Max")
        layout.operator("thermal.make_review_ready", text="Make Review Ready", icon="CAMERA_DATA")
        layout.label(text=context.scene.thermal.last_result or "")


classes = (VIEW3D_PT_thermal_review,)
