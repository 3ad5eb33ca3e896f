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
        if settings.running:  # greys out New Survey and Bake: a crash could leave it set
            col.operator("thermal.reset_job_state", text="Reset (if a job crashed)", icon="LOOP_BACK")
        if settings.last_result:
            layout.label(text=settings.last_result, icon="INFO")
        _draw_georeference(context, layout.box())


def _draw_georeference(context, box):
    """The scene's CRS: place it or take it back, and the orthomosaic of its baked twin."""
    from ..thermal_addon.scene.georeference import placed

    settings = context.scene.thermal
    box.label(text="Georeference", icon="WORLD")
    if placed(context.scene):
        box.label(text=f"In {settings.georeference_crs}")
        box.label(text="Origin at " + ", ".join(str(v) for v in settings.georeference_offset))
        box.operator("thermal.back_to_reconstruction", icon="LOOP_BACK")
    else:
        box.operator("thermal.place_in_crs", icon="ORIENTATION_GLOBAL")
    box.prop(settings, "ortho_gsd_auto")
    row = box.row(align=True)
    gsd = row.row(align=True)
    gsd.enabled = not settings.ortho_gsd_auto
    gsd.prop(settings, "ortho_gsd")
    row.operator("thermal.write_ortho", text="Orthomosaic", icon="IMAGE_DATA")


classes = (VIEW3D_PT_thermal_survey,)
