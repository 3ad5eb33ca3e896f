"""Operators, thin (read properties, call the library, report): one module per job, holding that
job's operators (probes.py: add, remove, fit, apply, write the radiometric line). Helpers start
with an underscore: _run_job (library errors become ERROR reports), _pick (what is under the mouse)."""

import bpy

from . import (
    add_projectors,
    bake_point_twin,
    bake_texture,
    components,
    correspondences,
    georeference,
    import_colmap,
    import_mesh,
    import_point_twin,
    inspect_components,
    new_survey,
    point_profile,
    probes,
    review_ready,
    sequence,
    set_active_camera,
    solo_projector,
    tag_components,
    tune_rig,
    write_report,
)

_modules = (new_survey, import_colmap, import_mesh, import_point_twin, set_active_camera, add_projectors,
            solo_projector, bake_texture, bake_point_twin,
            probes, tune_rig, correspondences, components, tag_components, inspect_components, point_profile,
            write_report, georeference, sequence, review_ready)
classes = tuple(cls for module in _modules for cls in module.classes)


def _menu_import(self, context):
    self.layout.operator(import_colmap.THERMAL_OT_import_colmap.bl_idname, text="COLMAP Model (Thermal Twin)")
    self.layout.operator(import_mesh.THERMAL_OT_import_mesh.bl_idname, text="Mesh for Thermal Twin")
    self.layout.operator(import_point_twin.THERMAL_OT_import_point_twin.bl_idname, text="Point Twin (Thermal Twin)")
    self.layout.operator(sequence.THERMAL_OT_add_sequence_twin.bl_idname, text="Sequence Twin (Thermal Twin)")


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(_menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(_menu_import)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
