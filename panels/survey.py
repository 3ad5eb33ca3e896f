import bpy


class VIEW3D_PT_thermal_survey(bpy.types.Panel):
    bl_label = "Survey"
    bl_idname = "VIEW3D_PT_thermal_survey"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Thermal"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.thermal
        layout.prop(settings, "survey_path")
        col = layout.column(align=True)
        col.operator("thermal.import_colmap", icon="IMPORT")
        col.operator("thermal.import_mesh", icon="MESH_DATA")
        col.operator("thermal.set_active_camera", icon="CAMERA_DATA")
        if settings.last_result:
            layout.label(text=settings.last_result)


classes = (VIEW3D_PT_thermal_survey,)
