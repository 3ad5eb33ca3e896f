import bpy

from ..thermal_addon.scene.active import active_thermal_camera
from ._run_job import run_job


class THERMAL_OT_set_active_camera(bpy.types.Operator):
    """Make the active camera the scene camera, with its own resolution and pixel aspect"""

    bl_idname = "thermal.set_active_camera"
    bl_label = "Set Active Camera"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return active_thermal_camera(context) is not None

    def execute(self, context):
        from ..thermal_addon.scene.camera_objects import activate_camera

        obj = active_thermal_camera(context)

        def job():
            activate_camera(context.scene, obj)
            r = context.scene.render
            return f"{obj.name}: {r.resolution_x}x{r.resolution_y}"

        return run_job(self, job)


classes = (THERMAL_OT_set_active_camera,)
