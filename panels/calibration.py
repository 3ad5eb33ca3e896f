import bpy

from ..thermal_addon.scene.bake_result import BAKED_IMAGE
from ._base import ThermalPanel


class VIEW3D_PT_thermal_calibration(ThermalPanel, bpy.types.Panel):
    """Contact probes against the baked raw values, and the radiometric line."""

    bl_label = "Calibration"
    bl_idname = "VIEW3D_PT_thermal_calibration"

    @classmethod
    def poll(cls, context):
        return BAKED_IMAGE in bpy.data.images or len(context.scene.thermal.probes) > 0

    def draw(self, context):
        layout = self.layout
        s = context.scene.thermal
        row = layout.row(align=True)
        row.operator("thermal.add_probe", text="Add Probe", icon="EMPTY_SINGLE_ARROW")
        row.prop(s, "probe_radius")
        for i, probe in enumerate(s.probes):
            row = layout.row(align=True)
            row.alert = probe.outlier
            row.prop(probe, "temperature_c", text=f"{i + 1}")
            row.label(text=f"raw {probe.raw:.6g} ({probe.texels}) res {probe.residual_c:+.3f}")
            row.operator("thermal.remove_probe", text="", icon="X").index = i
        col = layout.column(align=True)
        col.operator("thermal.fit_radiometry", icon="GRAPH")
        col.operator("thermal.apply_radiometry", icon="CHECKMARK")
        col.operator("thermal.write_radiometry", text="Write Line to Survey", icon="FILE_TICK")
        box = layout.box()
        box.label(text="Geometry: 2D-3D pairs", icon="CON_CAMERASOLVER")
        row = box.row(align=True)
        row.operator("thermal.add_correspondence_point", text="Point", icon="EMPTY_SINGLE_ARROW")
        row.operator("thermal.pick_correspondence_pixel", text="Pixel", icon="RESTRICT_SELECT_OFF")
        done = [c for c in s.correspondences if c.has_pixel and c.has_point]
        box.label(text=f"{len(done)} complete pairs, {len(s.correspondences) - len(done)} open")
        col = box.column(align=True)
        col.operator("thermal.solve_thermal_pose", icon="CAMERA_DATA")
        col.operator("thermal.refine_thermal_camera", icon="MODIFIER")
        col.operator("thermal.solve_thermal_rig", icon="CON_CHILDOF")
        if s.has_fit:
            box = layout.box()
            box.prop(s, "slope")
            box.prop(s, "intercept")
            box.label(text=f"R2 {s.fit_r2:.4f}  RMSE {s.fit_rmse_c:.3f} C  LOO {s.fit_loo_rmse_c:.3f} C")
            box.label(text="Plot: image 'Thermal Calibration Plot'", icon="IMAGE_DATA")


classes = (VIEW3D_PT_thermal_calibration,)
