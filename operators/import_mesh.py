import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from ._frame import reconstruction_frame
from ._run_job import run_job


class THERMAL_OT_import_mesh(bpy.types.Operator, ImportHelper):
    """Import a mesh (PLY, OBJ, GLB/GLTF, STL) in the reconstruction frame, keeping UVs, materials and names"""

    bl_idname = "thermal.import_mesh"
    bl_label = "Import Mesh for Thermal Twin"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default="*.obj;*.ply;*.stl;*.glb;*.gltf", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return reconstruction_frame(cls, context)

    def execute(self, context):
        from ..thermal_addon.scene.mesh_import import import_mesh

        def job():
            meshes = import_mesh(self.filepath)
            return f"Imported {len(meshes)} mesh objects from {self.filepath}"

        return run_job(self, job)


classes = (THERMAL_OT_import_mesh,)
