import bpy

from ._base import ThermalPanel


class VIEW3D_PT_thermal_survey(ThermalPanel, bpy.types.Panel):
    bl_label = "Survey"
    bl_idname = "VIEW3D_PT_thermal_survey"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.thermal
        layout.prop(settings, "survey_path")
        col = layout.column(align=True)
        col.operator("thermal.new_survey_from_images", icon="FILE_FOLDER")
        col.operator("thermal.add_projectors", icon="LIGHT_SPOT")
        col.operator("thermal.import_colmap", icon="IMPORT")
        col.operator("thermal.import_mesh", icon="MESH_DATA")
        col.operator("thermal.import_point_twin", icon="POINTCLOUD_DATA")
        col.operator("thermal.set_active_camera", icon="CAMERA_DATA")
        if settings.last_result:
            layout.label(text=settings.last_result, icon="INFO")


classes = (VIEW3D_PT_thermal_survey,)
