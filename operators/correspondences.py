"""2D-3D correspondences: click a surface point in the viewport and its pixel in the thermal image
(Image Editor), then solve the projector's pose, the rig, or the camera's focal length and k1."""

import bpy
from bpy.props import BoolProperty, FloatVectorProperty, StringProperty

from ..thermal_addon.scene.active import active_projector
from ._frame import reconstruction_frame
from ._pick import take_mouse_location
from ._run_job import run_job


def _image_name(context, explicit=""):
    """The thermal image the pair belongs to: explicit, else the active projector's."""
    if explicit:
        return explicit
    proj = active_projector(context)
    if proj is None:
        return ""
    from ..thermal_addon.scene.correspondences import image_of

    return image_of(proj)


class THERMAL_OT_add_correspondence_point(bpy.types.Operator):
    """Start a 2D-3D pair for the active projector's thermal image with the surface point under the mouse"""

    bl_idname = "thermal.add_correspondence_point"
    bl_label = "Add Correspondence Point"
    bl_options = {"REGISTER", "UNDO"}

    location: FloatVectorProperty(name="Location", size=3, subtype="TRANSLATION")
    image: StringProperty(name="Image", description="Thermal image of the pair (default: the active projector's)")

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        return active_projector(context) is not None or bool(context.scene.thermal.correspondences)

    def invoke(self, context, event):
        if not take_mouse_location(self, context, event):
            return {"CANCELLED"}
        return self.execute(context)

    def execute(self, context):
        from ..thermal_addon.base.errors import InputError
        from ..thermal_addon.scene.correspondences import add_point

        def job():
            image = _image_name(context, self.image)
            if not image:
                raise InputError("make a thermal projector active first (its image gets the pair)")
            add_point(context.scene, image, tuple(self.location))
            return f"Point added for {image}: now click its pixel in the thermal image (Image Editor)"

        return run_job(self, job)


class THERMAL_OT_pick_correspondence_pixel(bpy.types.Operator):
    """Give the oldest open 2D-3D pair of this thermal image the pixel under the mouse (Image Editor)"""

    bl_idname = "thermal.pick_correspondence_pixel"
    bl_label = "Pick Correspondence Pixel"
    bl_options = {"REGISTER", "UNDO"}

    pixel: FloatVectorProperty(name="Pixel", size=2, description="COLMAP pixel (pixel centre at +0.5)")
    image: StringProperty(name="Image", description="Thermal image (default: the one shown, or the active projector's)")

    @classmethod
    def poll(cls, context):
        return reconstruction_frame(cls, context)

    def invoke(self, context, event):
        space = context.space_data
        if context.area and context.area.type == "IMAGE_EDITOR" and space.image is not None:
            u, v = context.region.view2d.region_to_view(event.mouse_region_x, event.mouse_region_y)
            w, h = space.image.size
            self.pixel = (u * w, (1.0 - v) * h)  # Blender's image v runs up, COLMAP's y down
            from ..thermal_addon.scene.projectors import projectors

            shown = [p for p in projectors(context.scene) if p.data.thermal.image == space.image]
            if shown:
                from ..thermal_addon.scene.correspondences import image_of

                self.image = image_of(shown[0])
        return self.execute(context)

    def execute(self, context):
        from ..thermal_addon.base.errors import InputError
        from ..thermal_addon.scene.correspondences import set_pixel

        def job():
            image = _image_name(context, self.image)
            if not image:
                raise InputError("show a projector's thermal image in the Image Editor, or make a projector active")
            set_pixel(context.scene, image, tuple(self.pixel))
            return f"Pixel ({self.pixel[0]:.1f}, {self.pixel[1]:.1f}) for {image}"

        return run_job(self, job)


class THERMAL_OT_solve_thermal_pose(bpy.types.Operator):
    """Solve the active projector's pose from its image's 2D-3D pairs (at least 6)"""

    bl_idname = "thermal.solve_thermal_pose"
    bl_label = "Solve Thermal Pose"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        return active_projector(context) is not None

    def execute(self, context):
        from ..thermal_addon.scene.correspondences import solve_pose

        proj = active_projector(context)
        return run_job(self, lambda: f"{proj.name}: pose solved, reprojection RMS "
                                           f"{solve_pose(context.scene, proj):.2f} px")


class THERMAL_OT_refine_thermal_camera(bpy.types.Operator):
    """Refine the thermal camera's focal length (and k1) with every image that has 6 or more pairs"""

    bl_idname = "thermal.refine_thermal_camera"
    bl_label = "Refine Focal Length and k1"
    bl_options = {"REGISTER", "UNDO"}

    refine_k1: BoolProperty(name="Refine k1", default=True, description="Also refine the first distortion term")

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        return len(context.scene.thermal.correspondences) >= 6

    def execute(self, context):
        from ..thermal_addon.scene.correspondences import refine_camera

        def job():
            r = refine_camera(context.scene, self.refine_k1)
            return (f"f {r.camera.focal[0]:.2f} px, params {', '.join(f'{p:.5g}' for p in r.camera.params[:5])}: "
                    f"RMS {r.rms_px_before:.2f} -> {r.rms_px:.2f} px over {len(r.poses)} images")

        return run_job(self, job)


class THERMAL_OT_solve_thermal_rig(bpy.types.Operator):
    """Average the solved thermal poses against their RGB cameras into the rig (thermal_from_rgb), place
    every projector by it, and write it into the survey's [thermal.rig]"""

    bl_idname = "thermal.solve_thermal_rig"
    bl_label = "Solve Thermal Rig"
    bl_options = {"REGISTER", "UNDO"}

    write: BoolProperty(name="Write to Survey", default=True, description="Write [thermal.rig] into the survey")

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        return len(context.scene.thermal.correspondences) >= 6

    def execute(self, context):
        from ..thermal_addon.scene.correspondences import solve_rig

        def job():
            rig = solve_rig(context.scene)
            s = context.scene.thermal
            msg = f"rig translation {', '.join(f'{t * 100:.1f}' for t in rig.translation)} cm"
            if self.write and s.survey_path:
                from ..thermal_addon.survey.write import write_rig

                write_rig(bpy.path.abspath(s.survey_path), rig)
                msg += f"; written into {s.survey_path}"
            return msg

        return run_job(self, job)


classes = (THERMAL_OT_add_correspondence_point, THERMAL_OT_pick_correspondence_pixel, THERMAL_OT_solve_thermal_pose,
           THERMAL_OT_refine_thermal_camera, THERMAL_OT_solve_thermal_rig)
