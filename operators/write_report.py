"""Write the inspection report of the scene into a folder."""

import bpy
from bpy.props import StringProperty

from ..thermal_addon.scene.active import active_mesh
from ..thermal_addon.scene.bake_result import BAKED_IMAGE
from ._frame import reconstruction_frame
from ._run_job import run_with_progress


class THERMAL_OT_write_report(bpy.types.Operator):
    """Write report.json, components.csv, report.html, preview.png, the textures, a GLB for viewers and
    an IFC with Pset_ThermalInspection into a folder, from the baked texture of the active mesh"""

    bl_idname = "thermal.write_report"
    bl_label = "Write Thermal Report"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Folder", subtype="DIR_PATH", description="Where the report files go")

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        if active_mesh(context) is None or BAKED_IMAGE not in bpy.data.images:
            cls.poll_message_set("Bake the active mesh first (Bake panel)")
            return False
        return True

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ..thermal_addon.scene.report_from_scene import write_scene_report

        def job(progress):
            if not self.directory:
                from ..thermal_addon.base.errors import InputError

                raise InputError("choose a folder for the report")
            report = write_scene_report(context.scene, active_mesh(context), bpy.path.abspath(self.directory),
                                        progress=progress)
            return f"Report in {self.directory}: {len(report['components'])} components, " \
                   f"{len(report['anomalies'])} anomalies"

        return run_with_progress(self, context, job)


classes = (THERMAL_OT_write_report,)
