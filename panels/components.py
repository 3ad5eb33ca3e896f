import json

import bpy

from ..thermal_addon.scene.active import active_mesh
from ._base import ThermalPanel


class THERMAL_UL_components(bpy.types.UIList):
    """The component table: colour, name, type, id."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.prop(item, "colour", text="")
        row.prop(item, "name", text="", emboss=False)
        row.label(text=f"{item.type}  #{item.id}")


class THERMAL_UL_anomalies(bpy.types.UIList):
    """Found anomalies; picking one frames its marker."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row()
        row.label(text=item.name, icon="ERROR" if item.kind == "warm" else "FREEZE")
        unit = " C" if data.statistics_units == "C" else " raw"  # raw before the radiometric line is applied
        row.label(text=f"{item.peak_delta_c:+.1f}{unit}  {item.area_m2:.2f} m2")


def _draw_statistics(layout, settings, name):
    try:
        stats = json.loads(settings.statistics_json or "{}").get(name)
    except ValueError:
        stats = None
    if not stats:
        return
    col = layout.column(align=True)
    col.label(text=f"Area {stats['area_m2']:.2f} m2, observed {stats['observed_fraction']:.0%}")
    unit = " C" if settings.statistics_units == "C" else " raw"
    if "mean_c" in stats:
        col.label(text=f"Mean {stats['mean_c']:.2f}{unit}  std {stats['std_c']:.2f}")
        col.label(text=f"Min {stats['min_c']:.2f}  max {stats['max_c']:.2f}  p95 {stats['p95_c']:.2f}{unit}")
    if settings.statistics_units != "C":
        col.label(text="Raw values: limits in C need the radiometric line (Calibration)", icon="INFO")
        col.label(text=f"Views per point {stats['mean_views']:.1f}")


class VIEW3D_PT_thermal_components(ThermalPanel, bpy.types.Panel):
    """Tag faces with building components; statistics and anomalies per component."""

    bl_label = "Components"
    bl_idname = "VIEW3D_PT_thermal_components"

    @classmethod
    def poll(cls, context):
        return active_mesh(context) is not None or len(context.scene.thermal.components) > 0

    def draw(self, context):
        layout = self.layout
        s = context.scene.thermal
        col = layout.column(align=True)
        col.label(text="Tag from:")
        row = col.row(align=True)
        row.operator("thermal.tag_by_material", text="Materials")
        row.operator("thermal.tag_by_object", text="Objects")
        row = col.row(align=True)
        row.operator("thermal.tag_by_obj_groups", text="OBJ Groups")
        row.operator("thermal.tag_from_ifc", text="IFC")
        row = layout.row()
        row.template_list("THERMAL_UL_components", "", s, "components", s, "active_component_index", rows=4)
        side = row.column(align=True)
        side.operator("thermal.add_component", text="", icon="ADD")
        side.operator("thermal.remove_component", text="", icon="REMOVE")
        if 0 <= s.active_component_index < len(s.components):
            comp = s.components[s.active_component_index]
            box = layout.box()
            box.prop(comp, "type")
            box.prop(comp, "emissivity")
            row = box.row(align=True)
            row.prop(comp, "use_reflected", text="")
            sub = row.row()
            sub.enabled = comp.use_reflected
            sub.prop(comp, "reflected_c")
            box.prop(comp, "anomaly_mode")
            if comp.anomaly_mode != "OFF":
                row = box.row(align=True)
                row.prop(comp, "warm_c")
                row.prop(comp, "cold_c")
            if comp.ifc_guid:
                box.label(text=f"{comp.ifc_class} {comp.ifc_guid}", icon="LINKED")
            box.operator("thermal.assign_faces", icon="FACESEL")
            _draw_statistics(box, s, comp.name)
        col = layout.column(align=True)
        col.prop(s, "air_temperature_c")
        row = col.row(align=True)
        row.prop(s, "boundary_margin")
        row.prop(s, "min_anomaly_area")
        col.prop(s, "extremes_min_views")
        layout.operator("thermal.inspect_components", icon="VIEWZOOM")
        if len(s.anomalies):
            layout.label(text=f"Anomalies ({len(s.anomalies)})")
            layout.template_list("THERMAL_UL_anomalies", "", s, "anomalies", s, "active_anomaly_index", rows=3)
            layout.operator("thermal.frame_anomaly", text="Frame Anomaly", icon="ZOOM_SELECTED")
        layout.operator("thermal.point_profile", icon="GRAPH")
        layout.operator("thermal.write_report", icon="FILE_TEXT")

classes = (THERMAL_UL_components, THERMAL_UL_anomalies, VIEW3D_PT_thermal_components)
