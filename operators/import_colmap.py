import bpy
from bpy.props import BoolProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..thermal_addon.scene.registration import ensure_registered
from ._frame import reconstruction_frame
from ._run_job import require_finite, run_job


class THERMAL_OT_import_colmap(bpy.types.Operator, ImportHelper):
    """Import a COLMAP sparse model (binary or text) with exact cameras, including distortion"""

    bl_idname = "thermal.import_colmap"
    bl_label = "Import COLMAP Model"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    directory: StringProperty(subtype="DIR_PATH", description="Folder with cameras, images and points3D")
    filter_folder: BoolProperty(default=True, options={"HIDDEN"})
    filename_ext = ""
    rgb_images: StringProperty(
        name="RGB Images",
        subtype="DIR_PATH",
        description="Optional folder of the RGB images, shown as camera backgrounds",
    )
    import_points: BoolProperty(name="Sparse Points", default=True, description="Import the 3D points with colours")
    point_radius: FloatProperty(
        name="Point Radius", default=0.0, min=0.0, description="Render radius of the points (0: from camera spacing)"
    )

    @classmethod
    def poll(cls, context):
        return reconstruction_frame(cls, context)

    def execute(self, context):
        from ..thermal_addon.scene.colmap_import import import_colmap

        ensure_registered()
        folder = self.directory or self.filepath

        def job():
            require_finite("Point Radius", self.point_radius)
            result = import_colmap(folder, self.rgb_images or None, self.point_radius or None, self.import_points)
            n = len(result.model.points) if result.points else 0
            return f"Imported {len(result.cameras)} cameras and {n} points from {folder}"

        return run_job(self, job)


classes = (THERMAL_OT_import_colmap,)
