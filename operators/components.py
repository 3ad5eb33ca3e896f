"""Component table operators: add a component, remove one."""

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty

from ..thermal_addon.inspection.components import TYPES
from ._run_job import run_job


class THERMAL_OT_add_component(bpy.types.Operator):
    """Add a building component to the table (faces are tagged with it afterwards)"""

    bl_idname = "thermal.add_component"
    bl_label = "Add Thermal Component"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Name", default="wall")
    type: EnumProperty(name="Type", items=[(t, t.title(), "") for t in TYPES], default="wall")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        from ..thermal_addon.scene.components import ensure_component, find_component

        def job():
            existed = find_component(context.scene, self.name) is not None
            row = ensure_component(context.scene, self.name, self.type)
            context.scene.thermal.active_component_index = list(context.scene.thermal.components).index(row)
            return f"Component {row.name!r} {'exists' if existed else 'added'} (id {row.id})"

        return run_job(self, job)


class THERMAL_OT_remove_component(bpy.types.Operator):
    """Remove the component from the table; its faces become untagged"""

    bl_idname = "thermal.remove_component"
    bl_label = "Remove Thermal Component"
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(name="Index", default=-1, description="Row to remove (-1: the active one)")

    @classmethod
    def poll(cls, context):
        return len(context.scene.thermal.components) > 0

    def execute(self, context):
        from ..thermal_addon.scene.components import remove_component

        s = context.scene.thermal
        index = s.active_component_index if self.index < 0 else self.index

        def job():
            name = s.components[index].name if 0 <= index < len(s.components) else "?"
            remove_component(context.scene, index)
            s.active_component_index = min(s.active_component_index, len(s.components) - 1)
            return f"Removed component {name!r}"

        return run_job(self, job)


classes = (THERMAL_OT_add_component, THERMAL_OT_remove_component)
