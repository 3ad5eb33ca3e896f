"""Per-component statistics and anomalies of the baked texture."""

import bpy

from ..thermal_addon.scene.active import active_mesh
from ..thermal_addon.scene.bake_result import BAKED_IMAGE
from ._frame import reconstruction_frame
from ._run_job import run_job


class THERMAL_OT_inspect_components(bpy.types.Operator):
    """Area-weighted statistics per component and the anomalies beyond each component's thresholds,
    from the baked temperature texture of the active mesh (markers at the anomalies)"""

    bl_idname = "thermal.inspect_components"
    bl_label = "Component Statistics and Anomalies"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        if active_mesh(context) is None or BAKED_IMAGE not in bpy.data.images:
            cls.poll_message_set("Bake the active mesh first (Bake panel)")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.scene.inspect_scene import inspect_scene

        target = active_mesh(context)

        def job():
            context.window_manager.progress_begin(0, 1)
            try:
                found, _, _, units = inspect_scene(context.scene, target)
            finally:
                context.window_manager.progress_end()
            raw = "" if units == "C" else ("; the values are raw, not degrees C: fit and apply the radiometric line "
                                           "(Calibration) before reading limits in C")
            return (f"{len(found.statistics)} components, {len(found.anomalies)} anomalies "
                    f"(min/max margin {found.boundary_margin_m * 100:.1f} cm){raw}")

        return run_job(self, job)


class THERMAL_OT_frame_anomaly(bpy.types.Operator):
    """Select an anomaly's marker and centre the 3D views on it"""

    bl_idname = "thermal.frame_anomaly"
    bl_label = "Frame Thermal Anomaly"
    bl_options = {"REGISTER"}

    index: bpy.props.IntProperty(name="Index", default=-1, description="Anomaly to frame (-1: the active one)")

    @classmethod
    def poll(cls, context):
        return len(context.scene.thermal.anomalies) > 0

    def execute(self, context):
        from ..thermal_addon.scene.anomaly_markers import frame_anomaly

        s = context.scene.thermal
        index = s.active_anomaly_index if self.index < 0 else self.index
        if not 0 <= index < len(s.anomalies):
            self.report({"ERROR"}, f"No anomaly {index + 1}")
            return {"CANCELLED"}
        if not frame_anomaly(context, s.anomalies[index]):
            self.report({"ERROR"}, f"The marker of {s.anomalies[index].name!r} was deleted: inspect again")
            return {"CANCELLED"}
        return {"FINISHED"}


classes = (THERMAL_OT_inspect_components, THERMAL_OT_frame_anomaly)
