"""Manual tuning: the active projector's camera and rig (edited live in the Projectors panel) for
every projector, and into the survey."""

import bpy

from ..thermal_addon.scene.active import active_projector
from ._frame import reconstruction_frame
from ._run_job import run_job


class THERMAL_OT_apply_rig_to_all(bpy.types.Operator):
    """Place every projector by the active projector's rig (its pose against its RGB camera) and give
    them its camera model: what was tuned on one view holds for the whole survey"""

    bl_idname = "thermal.apply_rig_to_all"
    bl_label = "Apply Camera and Rig to All Projectors"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        obj = active_projector(context)
        return obj is not None and obj.parent is not None

    def execute(self, context):
        from ..thermal_addon.scene.correspondences import place_by_rig, rig_of
        from ..thermal_addon.scene.projectors import projectors

        src = active_projector(context)

        def job():
            camera = src.data.thermal.camera.to_camera()
            rig = rig_of(src)
            for p in projectors(context.scene):
                if p != src:
                    p.data.thermal.camera.set_camera(camera)
            n = place_by_rig(context.scene, rig)
            return f"{n} projectors placed by the rig of {src.name}"

        return run_job(self, job)


class THERMAL_OT_write_camera_rig(bpy.types.Operator):
    """Write the active projector's camera model ([thermal.camera]) and rig ([thermal.rig]) into the survey"""

    bl_idname = "thermal.write_camera_rig"
    bl_label = "Write Camera and Rig to Survey"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        obj = active_projector(context)
        return obj is not None and obj.parent is not None and bool(context.scene.thermal.survey_path)

    def execute(self, context):
        from ..thermal_addon.scene.correspondences import rig_of
        from ..thermal_addon.survey.write import write_rig, write_thermal_camera

        src = active_projector(context)
        path = bpy.path.abspath(context.scene.thermal.survey_path)

        def job():
            rig = rig_of(src)
            write_thermal_camera(path, src.data.thermal.camera.to_camera())
            write_rig(path, rig)
            return f"Wrote [thermal.camera] and [thermal.rig] of {src.name} into {path}"

        return run_job(self, job)


classes = (THERMAL_OT_apply_rig_to_all, THERMAL_OT_write_camera_rig)
