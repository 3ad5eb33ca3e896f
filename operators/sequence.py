"""Sequence twins: add a `thermal sequence` folder, Snapshot what it shows."""

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from ._frame import reconstruction_frame
from ._run_job import run_job


class THERMAL_OT_add_sequence_twin(bpy.types.Operator, ImportHelper):
    """Add the twin of a folder that thermal sequence wrote: its mesh shows the frame under the
    timeline cursor (scrub to play the record), its rise, or a processed map (TSR, PPT, contrast)"""

    bl_idname = "thermal.add_sequence_twin"
    bl_label = "Add Sequence Twin"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ""
    use_filter_folder = True
    directory: StringProperty(subtype="DIR_PATH")
    filter_glob: StringProperty(default="report.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return reconstruction_frame(cls, context)

    def execute(self, context):
        from ..thermal_addon.scene.sequence_view import add_sequence_twin

        def job():
            obj = add_sequence_twin(context.scene, bpy.path.abspath(self.directory))
            context.view_layer.objects.active = obj
            n = len(context.scene.thermal.sequence_positions)
            return f"Sequence twin {obj.name!r}: {n} positions; scrub the timeline to play the frames"

        return run_job(self, job)


class THERMAL_OT_sequence_snapshot(bpy.types.Operator):
    """Keep what the sequence twin shows now (this frame, its rise or a map) as an image of its own,
    packed into the .blend (the IR3D Snapshot)"""

    bl_idname = "thermal.sequence_snapshot"
    bl_label = "Snapshot"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        from ..thermal_addon.scene.sequence_view import sequence_target

        if sequence_target(context.scene) is None:
            cls.poll_message_set("Needs a sequence twin (Add Sequence Twin)")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.scene.sequence_view import snapshot

        def job():
            return f"Snapshot kept as image {snapshot(context.scene).name!r}"

        return run_job(self, job)


classes = (THERMAL_OT_add_sequence_twin, THERMAL_OT_sequence_snapshot)
