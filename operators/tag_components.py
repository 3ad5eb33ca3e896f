"""Tagging faces with components: selected faces, by material, by object, by OBJ group, from IFC."""

import bpy
from bpy.props import FloatProperty, StringProperty

from ..thermal_addon.scene.active import active_mesh
from ._frame import reconstruction_frame
from ._run_job import run_job


def _active_row(context):
    s = context.scene.thermal
    return s.components[s.active_component_index] if 0 <= s.active_component_index < len(s.components) else None


class THERMAL_OT_assign_faces(bpy.types.Operator):
    """Tag the selected faces (Edit Mode) with the active component"""

    bl_idname = "thermal.assign_faces"
    bl_label = "Assign Selected Faces to Component"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = active_mesh(context)
        return obj is not None and _active_row(context) is not None

    def execute(self, context):
        from ..thermal_addon.scene.components import selected_faces, tag_faces

        obj, row = active_mesh(context), _active_row(context)
        was_edit = obj.mode == "EDIT"
        if was_edit:
            bpy.ops.object.mode_set(mode="OBJECT")  # flush the edit-mode selection into the mesh

        def job():
            sel = selected_faces(obj)
            if not sel.any():
                from ..thermal_addon.base.errors import InputError

                raise InputError(f"no faces of {obj.name!r} are selected")
            return f"{tag_faces(obj, sel, row)} faces of {obj.name} -> {row.name}"

        try:
            return run_job(self, job)
        finally:
            if was_edit:
                bpy.ops.object.mode_set(mode="EDIT")


class THERMAL_OT_tag_by_material(bpy.types.Operator):
    """One component per material of the selected meshes; faces take their material's component"""

    bl_idname = "thermal.tag_by_material"
    bl_label = "Components from Materials"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return any(o.type == "MESH" and o.material_slots for o in context.selected_objects)

    def execute(self, context):
        from ..thermal_addon.scene.components import tag_by_material

        objs = [o for o in context.selected_objects if o.type == "MESH"]
        return run_job(self, lambda: "Components from materials: " + ", ".join(
            tag_by_material(context.scene, objs)))


class THERMAL_OT_tag_by_object(bpy.types.Operator):
    """One component per selected mesh object (all its faces)"""

    bl_idname = "thermal.tag_by_object"
    bl_label = "Components from Objects"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return any(o.type == "MESH" for o in context.selected_objects)

    def execute(self, context):
        from ..thermal_addon.scene.components import tag_by_object

        objs = [o for o in context.selected_objects if o.type == "MESH"]
        return run_job(self, lambda: f"Components from objects: {', '.join(tag_by_object(context.scene, objs))}")


class THERMAL_OT_tag_by_obj_groups(bpy.types.Operator):
    """One component per group (g) of the OBJ file the active mesh was imported from"""

    bl_idname = "thermal.tag_by_obj_groups"
    bl_label = "Components from OBJ Groups"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="OBJ File", subtype="FILE_PATH",
                             description="The OBJ file (default: the file the mesh was imported from)")

    @classmethod
    def poll(cls, context):
        return active_mesh(context) is not None

    def execute(self, context):
        from ..thermal_addon.base.errors import InputError
        from ..thermal_addon.scene.components import tag_by_obj_groups

        obj = active_mesh(context)
        path = bpy.path.abspath(self.filepath) if self.filepath else obj.get("thermal_source", "")

        def job():
            if not str(path).lower().endswith(".obj"):
                raise InputError(f"{obj.name!r} was not imported from an OBJ file: choose one")
            return f"Components from OBJ groups: {', '.join(tag_by_obj_groups(context.scene, obj, path))}"

        return run_job(self, job)


class THERMAL_OT_tag_from_ifc(bpy.types.Operator):
    """Import the elements of an IFC file (one wireframe object per IfcElement, GlobalId kept) and tag
    each face of the active mesh with the nearest element"""

    bl_idname = "thermal.tag_from_ifc"
    bl_label = "Components from IFC"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="IFC File", subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.ifc", options={"HIDDEN"})
    max_distance: FloatProperty(name="Max Distance", default=0.25, min=0.0, subtype="DISTANCE",
                                description="Faces farther than this from every element stay untagged")

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        return active_mesh(context) is not None

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ..thermal_addon.scene.ifc_import import import_ifc, tag_by_nearest_element

        target = active_mesh(context)

        def job():
            elements = import_ifc(bpy.path.abspath(self.filepath))
            counts = tag_by_nearest_element(context.scene, target, elements, self.max_distance)
            context.scene.thermal.ifc_path = self.filepath
            return f"{len(elements)} IFC elements; tagged {sum(counts.values())} of {len(target.data.polygons)} faces"

        return run_job(self, job)


classes = (THERMAL_OT_assign_faces, THERMAL_OT_tag_by_material, THERMAL_OT_tag_by_object, THERMAL_OT_tag_by_obj_groups,
           THERMAL_OT_tag_from_ifc)
