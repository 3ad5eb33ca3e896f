from pathlib import Path

import bpy

from ._frame import reconstruction_frame
from ._run_job import run_with_progress


class THERMAL_OT_add_projectors(bpy.types.Operator):
    """Load the scene's survey: COLMAP cameras and points, the mesh, and one thermal projector per image"""

    bl_idname = "thermal.add_projectors"
    bl_label = "Add Thermal Projectors"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        if not context.scene.thermal.survey_path:
            cls.poll_message_set("Pick the survey.toml first (Survey panel)")
            return False
        return True

    def execute(self, context):
        def job(progress):
            from ..thermal_addon.app.open_survey import open_survey

            opened = open_survey(context.scene, context.view_layer,
                                 Path(bpy.path.abspath(context.scene.thermal.survey_path)), progress)
            for message in opened.warnings:
                self.report({"WARNING"}, message)
            return opened.summary

        return run_with_progress(self, context, job)


classes = (THERMAL_OT_add_projectors,)
