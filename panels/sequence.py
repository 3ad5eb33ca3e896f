import bpy

from ._base import ThermalPanel


class VIEW3D_PT_thermal_sequence(ThermalPanel, bpy.types.Panel):
    """Active thermography: the positions of a sequence twin, what it shows, and the processing."""

    bl_label = "Sequence"
    bl_idname = "VIEW3D_PT_thermal_sequence"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        s = context.scene.thermal
        col = layout.column(align=True)
        col.operator("thermal.map_sequences", icon="RENDER_ANIMATION")
        col.operator("thermal.add_sequence_twin", icon="SEQUENCE")
        if not len(s.sequence_positions):
            layout.label(text="No sequence twin in this scene")
            return
        layout.label(text=s.sequence_processing, icon="MODIFIER")
        layout.prop(s, "sequence_display", expand=True)
        if s.sequence_display == "MAP":
            layout.prop(s, "sequence_map")
        else:
            col = layout.column(align=True)
            for k, pos in enumerate(s.sequence_positions):
                row = col.row(align=True)
                row.label(text=f"{pos.name}: {pos.frames} frames at {pos.rate_hz:g} Hz",
                          icon="RADIOBUT_ON" if k == s.sequence_position else "RADIOBUT_OFF")
            layout.prop(s, "sequence_position")
            layout.prop(context.scene, "frame_current", text="Frame")
        layout.operator("thermal.sequence_snapshot", text="Snapshot", icon="IMAGE_DATA")
        layout.operator("thermal.point_profile", text="Curve at a Point (Point Profile)", icon="GRAPH")
        if s.last_result:
            layout.label(text=s.last_result, icon="INFO")


classes = (VIEW3D_PT_thermal_sequence,)
