import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from ._frame import reconstruction_frame
from ._run_job import run_job


class THERMAL_OT_import_point_twin(bpy.types.Operator, ImportHelper):
    """Add a point twin (the points.ply of a point bake, with its report.json) as points in false colour"""

    bl_idname = "thermal.import_point_twin"
    bl_label = "Add Point Twin"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".ply"
    filter_glob: StringProperty(default="points.ply;*.ply", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return reconstruction_frame(cls, context)

    def execute(self, context):
        from ..thermal_addon.scene.point_twin import import_point_twin

        def job():
            obj = import_point_twin(self.filepath)
            return f"Added the point twin {obj.name} ({len(obj.data.vertices)} points)"

        return run_job(self, job)


classes = (THERMAL_OT_import_point_twin,)
