"""Thermal Point Profile: every view's value at a clicked surface point, and why views are out."""

import bpy
from bpy.props import FloatVectorProperty

from ..thermal_addon.scene.active import active_mesh
from ._frame import reconstruction_frame
from ._pick import take_mouse_location
from ._run_job import require_finite, run_job


class THERMAL_OT_point_profile(bpy.types.Operator):
    """Show, for the surface point under the mouse, the value from every view that sees it and the
    views rejected with the reason (a reflection shows as one view far from the rest)"""

    bl_idname = "thermal.point_profile"
    bl_label = "Thermal Point Profile"
    # an undo step: its chart image is scene data, which Ctrl+Z of a later step would otherwise drop too
    bl_options = {"REGISTER", "UNDO"}

    location: FloatVectorProperty(name="Location", size=3, subtype="TRANSLATION",
                                  description="Surface point (world); picked under the mouse in the viewport")

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        if active_mesh(context) is None:
            cls.poll_message_set("Select the baked mesh (or point twin) to profile")
            return False
        return True

    def invoke(self, context, event):
        if not take_mouse_location(self, context, event):
            return {"CANCELLED"}
        return self.execute(context)

    def execute(self, context):
        from ..thermal_addon.app.profile_run import point_twin_profile
        from ..thermal_addon.scene.point_profile import CHART_IMAGE, profile_at
        from ..thermal_addon.scene.sequence_view import FOLDER_KEY, profile_sequence

        def job():
            require_finite("Profile location", *self.location)
            obj = active_mesh(context)
            if obj.get(FOLDER_KEY):  # a sequence twin: the texel's curves T(t)
                curves = profile_sequence(context.scene, obj, tuple(self.location))
                return f"Curves of {len(curves)} position(s) at this point. Chart: image '{CHART_IMAGE}'"
            if obj.get("thermal_point_twin"):  # a point twin: its folder's survey and points
                entries = point_twin_profile(context.scene, obj, tuple(self.location))
            else:
                entries = profile_at(context.scene, obj, tuple(self.location))
            used = [e for e in entries if e.used]
            values = ", ".join(f"{e.value:.2f}" for e in used[:8]) + (" ..." if len(used) > 8 else "")
            return f"{len(used)} views see this point ({values}); {len(entries) - len(used)} rejected. " \
                   f"Chart: image '{CHART_IMAGE}'"

        return run_job(self, job)


classes = (THERMAL_OT_point_profile,)
