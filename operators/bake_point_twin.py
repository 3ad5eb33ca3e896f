"""Bake Point Twin: the survey's views onto its point cloud, into a folder, then the twin in the scene."""

import bpy
from bpy.props import StringProperty

from ._frame import reconstruction_frame
from ._run_job import run_with_progress


class THERMAL_OT_bake_point_twin(bpy.types.Operator):
    """Bake the survey's thermal images onto its point cloud ([reconstruction] points, or the COLMAP points
    with [bake] target = points) into a folder, and add the point twin to the scene"""

    bl_idname = "thermal.bake_point_twin"
    bl_label = "Bake Point Twin"
    bl_options = {"REGISTER"}  # the folder is written whatever undo does; the object can be deleted

    out: StringProperty(name="Output Folder", subtype="DIR_PATH",
                        description="Where points.ply, report.json and the view cache go")

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        s = context.scene.thermal
        return not s.running and bool(s.survey_path)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        from ..thermal_addon.app.point_bake import bake_point_twin_here

        if not self.out:
            self.report({"ERROR"}, "Bake Point Twin needs an output folder")
            return {"CANCELLED"}
        def job(progress):
            report, obj = bake_point_twin_here(bpy.path.abspath(context.scene.thermal.survey_path),
                                               bpy.path.abspath(self.out), progress=progress)
            cov = report["coverage"]
            return (f"Point twin {obj.name}: {cov['points_seen']} of {cov['points']} points seen by "
                    f"{len(report['views']['used'])} views, in {report['out']}")

        return run_with_progress(self, context, job)


classes = (THERMAL_OT_bake_point_twin,)
