import bpy

from ._base import ThermalPanel, has_projectors


class VIEW3D_PT_thermal_bake(ThermalPanel, bpy.types.Panel):
    bl_label = "Bake"
    bl_idname = "VIEW3D_PT_thermal_bake"

    @classmethod
    def poll(cls, context):
        return has_projectors(context)

    def draw(self, context):
        layout = self.layout
        settings = context.scene.thermal
        col = layout.column()
        col.prop(settings, "resolution")
        col.prop(settings, "fusion")
        col.prop(settings, "max_incidence_deg")
        col.prop(settings, "min_views")
        col.prop(settings, "harmonise")
        col.prop(settings, "engine")
        row = col.row()
        row.enabled = settings.engine == "cameralight"  # the projection engine runs on the CPU
        row.prop(settings, "device")
        more = col.column(heading="Sampling")  # the survey's [bake] keys the first Add Thermal Projectors set
        for name in ("lookup", "edge_margin_px", "component_edge_px", "chunks"):
            more.prop(settings, name)
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            layout.label(text="Select the mesh to bake onto", icon="INFO")
        col.prop(settings, "review_after_bake")
        if settings.running:
            layout.prop(settings, "progress", text="Baking (Esc cancels)", slider=True)
            layout.operator("thermal.reset_job_state", text="Reset (if a job crashed)", icon="LOOP_BACK")
        else:
            layout.operator("thermal.bake_texture", icon="RENDER_STILL")
            layout.operator("thermal.bake_point_twin", icon="POINTCLOUD_DATA")


classes = (VIEW3D_PT_thermal_bake,)
