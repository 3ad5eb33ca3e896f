"""Make Review Ready: the scene camera framing the twin, the legend in its view, Cycles with the
Standard view transform, the sparse points out of renders (what thermal_twin.blend opens with)."""

import bpy

from ..thermal_addon.scene.active import active_mesh
from ._run_job import run_job


class THERMAL_OT_make_review_ready(bpy.types.Operator):
    """Frame the baked twin with the scene camera "Thermal Twin View", put the legend in its view and set
    Cycles with the Standard view transform, so that F12 renders what a reviewer should see"""

    bl_idname = "thermal.make_review_ready"
    bl_label = "Make Thermal Twin Review Ready"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        from ..thermal_addon.scene.review import REVIEW_MODIFIER

        target = active_mesh(context)
        if target is None or REVIEW_MODIFIER not in target.modifiers:
            cls.poll_message_set("Select a baked mesh (one showing its false colour)")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.scene.twin_view import make_review_ready

        target = active_mesh(context)

        def job():
            cam = make_review_ready(context.scene, target)
            return f"{cam.name} frames {target.name}: F12 renders the review"

        return run_job(self, job)


class THERMAL_OT_reset_job_state(bpy.types.Operator):
    """Free the panels a job left greyed out: clear the scene's "running" flag when a bake or survey job
    crashed without ending (loading a file clears it too)"""

    bl_idname = "thermal.reset_job_state"
    bl_label = "Reset Thermal Job State"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        if not context.scene.thermal.running:
            cls.poll_message_set("No job is marked as running")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.scene.job_state import clear_running

        clear_running()
        self.report({"INFO"}, "Job state cleared: Bake and New Survey are available again")
        return {"FINISHED"}


classes = (THERMAL_OT_make_review_ready, THERMAL_OT_reset_job_state)
