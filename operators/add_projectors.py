import bpy

from ._frame import reconstruction_frame
from ._run_job import run_job


class THERMAL_OT_add_projectors(bpy.types.Operator):
    """Load the scene's survey: COLMAP cameras and points, the mesh, and one thermal projector per image"""

    bl_idname = "thermal.add_projectors"
    bl_label = "Add Thermal Projectors"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        return bool(context.scene.thermal.survey_path)

    def execute(self, context):
        from ..thermal_addon.app import survey_scene
        from ..thermal_addon.scene.projectors import set_display
        from ..thermal_addon.survey import load_survey

        settings = context.scene.thermal

        def job():
            from ..thermal_addon.app.bake_run import resolved_survey

            survey, _ = resolved_survey(load_survey(bpy.path.abspath(settings.survey_path)))  # 'auto' sized
            data = survey_scene.load_survey_scene(survey)
            # the survey's [bake] table becomes the scene's bake settings (the panel can change them)
            b = survey.bake
            settings.resolution, settings.fusion = b.resolution, b.fusion
            settings.max_incidence_deg, settings.min_views, settings.device = b.max_incidence_deg, b.min_views, b.device
            settings.engine = b.engine
            for _, obj in data.views:
                set_display(obj.data, settings.projector_review, settings.display_min, settings.display_max)
            view_layer = context.view_layer
            view_layer.objects.active = data.target
            settings.last_result = f"{len(data.views)} projectors on {data.target.name}"
            return f"Added {len(data.views)} thermal projectors for {survey.name}"

        return run_job(self, job)


classes = (THERMAL_OT_add_projectors,)
