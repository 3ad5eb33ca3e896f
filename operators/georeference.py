"""The scene in its CRS: place it (from the survey's [georeference]), take it back, and the thermal
orthomosaic of its baked twin."""

import bpy
from bpy.props import StringProperty

from ._run_job import run_job


class THERMAL_OT_place_in_crs(bpy.types.Operator):
    """Fit the survey's [georeference] (ground control points, the images' GPS or a fixed transform)
    and move the whole scene into that CRS, less a whole-kilometre offset so that Blender keeps
    millimetres"""

    bl_idname = "thermal.place_in_crs"
    bl_label = "Place in CRS"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        s = context.scene.thermal
        if s.running or not s.survey_path:
            cls.poll_message_set("Needs the scene's survey (Survey panel)")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.app.bake_run import georeference_section
        from ..thermal_addon.base.errors import InputError
        from ..thermal_addon.scene.georeference import place
        from ..thermal_addon.survey.schema import load_survey

        def job():
            survey = load_survey(bpy.path.abspath(context.scene.thermal.survey_path))
            if survey.georeference is None:
                raise InputError("the survey has no [georeference] section (crs and gcps, gps or transform)",
                                 survey.path)
            geo = georeference_section(survey)["georeference"]
            place(context.scene, geo)
            rms = f", RMS {geo['rms_m']:.3f} m" if geo.get("rms_m") is not None else ""
            offset = ", ".join(f"{v:.0f}" for v in geo["local_offset"])
            return f"Placed in {geo['crs']} ({geo['crs_name']}){rms}; Blender's origin is at {offset}"

        return run_job(self, job)


class THERMAL_OT_back_to_reconstruction(bpy.types.Operator):
    """Take the scene back to the reconstruction's own frame, where bakes, imports and profiles work
    (every object returns exactly where it was)"""

    bl_idname = "thermal.back_to_reconstruction"
    bl_label = "Back to Reconstruction Frame"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        from ..thermal_addon.scene.georeference import placed

        if not placed(context.scene):
            cls.poll_message_set("The scene is in the reconstruction frame already")
            return False
        return not context.scene.thermal.running

    def execute(self, context):
        from ..thermal_addon.scene.georeference import back_to_reconstruction

        def job():
            back_to_reconstruction(context.scene)
            return "Back in the reconstruction frame"

        return run_job(self, job)


class THERMAL_OT_write_ortho(bpy.types.Operator):
    """Write the true orthophoto of the baked twin in the scene's CRS: a temperature GeoTIFF (COG,
    float32, views per pixel in band 2, the source in band 3: the twin, or the projector that fills a
    pixel the twin has no texel for) with a false-colour PNG, world file and legend beside it"""

    bl_idname = "thermal.write_ortho"
    bl_label = "Write Thermal Orthomosaic"
    bl_options = {"REGISTER"}

    filepath: StringProperty(name="GeoTIFF", subtype="FILE_PATH", default="ortho.tif",
                             description="The GeoTIFF to write (ortho.png, .pgw, .prj and _legend.png beside it)")
    filter_glob: StringProperty(default="*.tif;*.tiff", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        from ..thermal_addon.scene.active import active_mesh
        from ..thermal_addon.scene.bake_result import temperature_image

        if not context.scene.thermal.georeference_json:
            cls.poll_message_set("Place the scene in its CRS first (needs [georeference] in the survey)")
            return False
        if active_mesh(context) is None or temperature_image() is None:
            cls.poll_message_set("Needs a baked twin: select its mesh")
            return False
        return not context.scene.thermal.running

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ..thermal_addon.app.ortho_run import scene_ortho
        from ..thermal_addon.scene.active import active_mesh

        def job():
            # the property is float32 (0.02 reads 0.0199999995): the gsd a person typed, so that
            # mosaics at one gsd share one pixel lattice
            settings = context.scene.thermal
            gsd = None if settings.ortho_gsd_auto else float(f"{settings.ortho_gsd:.6g}")
            r = scene_ortho(context.scene, active_mesh(context), bpy.path.abspath(self.filepath), gsd)
            for warning in r["warnings"]:
                self.report({"WARNING"}, warning)
            return (f"Orthomosaic {r['width']} x {r['height']} at {r['gsd']:g} in {r['crs']}, "
                    f"{100 * r['coverage']:.0f} % with a temperature: {r['out']}")

        return run_job(self, job)


classes = (THERMAL_OT_place_in_crs, THERMAL_OT_back_to_reconstruction, THERMAL_OT_write_ortho)
