import bpy
from bpy.props import BoolProperty

from ..thermal_addon.scene.active import active_projector
from ._run_job import run_job


class THERMAL_OT_solo_projector(bpy.types.Operator):
    """Render only the active thermal projector (or all of them again)"""

    bl_idname = "thermal.solo_projector"
    bl_label = "Solo Thermal Projector"
    bl_options = {"REGISTER", "UNDO"}

    all_on: BoolProperty(name="All On", default=False, description="Turn every projector back on")

    @classmethod
    def poll(cls, context):
        from ..thermal_addon.scene.projectors import projectors

        return bool(projectors(context.scene))

    def execute(self, context):
        from ..thermal_addon.scene.projectors import solo

        def job():
            target = None if self.all_on else active_projector(context)
            if not self.all_on and target is None:
                raise ValueError("select a thermal projector first")
            solo(context.scene, target)
            return "All projectors on" if target is None else f"Solo: {target.name}"

        try:
            return run_job(self, job)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


classes = (THERMAL_OT_solo_projector,)
