"""Sequence twins: map the survey's sequences, add a `thermal sequence` folder, Snapshot what it shows."""

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from ._frame import reconstruction_frame
from ._run_job import run_job, run_with_progress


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
    bl_label = "Thermal Sequence Snapshot"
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


class THERMAL_OT_map_sequences(bpy.types.Operator):
    """Map the survey's [[sequence]] positions onto the twin and process them (TSR, PPT, contrast)
    into a folder, as thermal sequence does, then add the sequence twin to the scene"""

    bl_idname = "thermal.map_sequences"
    bl_label = "Map Thermography Sequences"
    bl_options = {"REGISTER"}  # the folder is written whatever undo does; the twin can be deleted

    out: StringProperty(name="Output Folder", subtype="DIR_PATH",
                        description="Where the maps, the stacks (<position>.h5) and report.json go")

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        s = context.scene.thermal
        if s.running or not s.survey_path:
            cls.poll_message_set("Needs the scene's survey (Survey panel) with [[sequence]] tables")
            return False
        return True

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        from pathlib import Path

        from ..thermal_addon.app.requests import SequenceRequest
        from ..thermal_addon.app.sequence_run import run_sequence
        from ..thermal_addon.base.errors import InputError
        from ..thermal_addon.scene.sequence_view import add_sequence_twin

        def job(progress):
            if not self.out:
                raise InputError("Map Thermography Sequences needs an output folder")
            out = bpy.path.abspath(self.out)
            request = SequenceRequest(Path(bpy.path.abspath(context.scene.thermal.survey_path)), Path(out))
            report = run_sequence(request, progress=progress)
            obj = add_sequence_twin(context.scene, out)
            context.view_layer.objects.active = obj
            found = len(report["defects"].get("tsr_d2_max", []))
            return f"{len(report['positions'])} positions mapped into {out}; TSR finds {found} defect(s)"

        return run_with_progress(self, context, job)


classes = (THERMAL_OT_add_sequence_twin, THERMAL_OT_sequence_snapshot, THERMAL_OT_map_sequences)
