"""Probe operators: add one under the mouse, remove one, fit the line, apply it, write it back."""

import bpy
from bpy.props import FloatProperty, FloatVectorProperty, IntProperty

from ..thermal_addon.scene.active import active_mesh
from ._frame import reconstruction_frame
from ._pick import take_mouse_location
from ._run_job import require_finite, run_job


class THERMAL_OT_add_probe(bpy.types.Operator):
    """Place a contact probe on the surface under the mouse and enter its temperature"""

    bl_idname = "thermal.add_probe"
    bl_label = "Add Thermal Probe"
    bl_options = {"REGISTER", "UNDO"}

    location: FloatVectorProperty(name="Location", size=3, subtype="TRANSLATION")
    temperature_c: FloatProperty(name="Temperature (C)", default=20.0, description="What the contact probe read")

    @classmethod
    def poll(cls, context):
        return reconstruction_frame(cls, context)

    def invoke(self, context, event):
        if not take_mouse_location(self, context, event):
            return {"CANCELLED"}
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        from ..thermal_addon.scene.calibration import add_probe

        def job():
            require_finite("Probe location", *self.location)
            require_finite("Probe temperature", self.temperature_c)
            add_probe(context.scene, self.location, self.temperature_c)
            return f"Probe {len(context.scene.thermal.probes)}: {self.temperature_c:.2f} C"

        return run_job(self, job)


class THERMAL_OT_remove_probe(bpy.types.Operator):
    """Remove a contact probe"""

    bl_idname = "thermal.remove_probe"
    bl_label = "Remove Thermal Probe"
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(name="Index", default=0)

    @classmethod
    def poll(cls, context):
        return len(context.scene.thermal.probes) > 0

    def execute(self, context):
        from ..thermal_addon.scene.calibration import remove_probe

        return run_job(self, lambda: remove_probe(context.scene, self.index))


class THERMAL_OT_fit_radiometry(bpy.types.Operator):
    """Fit temperature = slope * raw + intercept to the probes (raw values from the baked texture)"""

    bl_idname = "thermal.fit_radiometry"
    bl_label = "Fit Radiometric Line"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if active_mesh(context) is None:
            cls.poll_message_set("Select the baked mesh the probes touch")
            return False
        if len(context.scene.thermal.probes) < 2:
            cls.poll_message_set("A line needs at least 2 probes (Add Probe)")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.scene.calibration import fit_probes

        def job():
            fit = fit_probes(context.scene, active_mesh(context))
            return (f"T = {fit.slope:.6g} raw + {fit.intercept:.6g}: R2 {fit.r2:.4f}, RMSE {fit.rmse_c:.3f} C, "
                    f"LOO {fit.loo_rmse_c:.3f} C, {len(fit.outliers)} outliers")

        return run_job(self, job)


class THERMAL_OT_apply_radiometry(bpy.types.Operator):
    """Turn the raw texture into degrees C with the fitted line (the raw texture is kept)"""

    bl_idname = "thermal.apply_radiometry"
    bl_label = "Apply Radiometric Line"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if active_mesh(context) is None or not context.scene.thermal.has_fit:
            cls.poll_message_set("Fit the radiometric line first, with the baked mesh active")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.scene.calibration import apply_fit

        return run_job(self, lambda: f"Wrote {apply_fit(context.scene, active_mesh(context)).name}")


class THERMAL_OT_write_radiometry(bpy.types.Operator):
    """Write the fitted line into the survey file's [radiometry] table"""

    bl_idname = "thermal.write_radiometry"
    bl_label = "Write Radiometric Line to Survey"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        s = context.scene.thermal
        if not s.has_fit or not s.survey_path:
            cls.poll_message_set("Fit the radiometric line first, in a scene with a survey")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.survey.write import write_radiometric_line

        s = context.scene.thermal
        path = bpy.path.abspath(s.survey_path)

        def job():
            import tomllib

            from ..thermal_addon.base.errors import InputError

            try:
                probes = tomllib.loads(open(path, encoding="utf-8").read()).get("radiometry", {}).get("probes")
            except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
                raise InputError(f"cannot read the survey ({exc})", path) from None
            write_radiometric_line(path, s.slope, s.intercept)
            kept = f"; probes = {probes!r} is kept as a comment (a survey gives probes or a line)" if probes else ""
            return f"Wrote the line into {path}{kept}"

        return run_job(self, job)


classes = (THERMAL_OT_add_probe, THERMAL_OT_remove_probe, THERMAL_OT_fit_radiometry, THERMAL_OT_apply_radiometry,
           THERMAL_OT_write_radiometry)
