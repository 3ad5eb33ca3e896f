import bpy

from ._frame import reconstruction_frame
from ._run_job import run_with_progress


class THERMAL_OT_add_projectors(bpy.types.Operator):
    """Load the scene's survey: COLMAP cameras and points, the mesh, and one thermal projector per image"""

    bl_idname = "thermal.add_projectors"
    bl_label = "Add Thermal Projectors"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        if not context.scene.thermal.survey_path:
            cls.poll_message_set("Pick the survey.toml first (Survey panel)")
            return False
        return True

    def execute(self, context):
        from ..thermal_addon.app import survey_scene
        from ..thermal_addon.bake.pairing import MISSING_THERMAL
        from ..thermal_addon.radiometry.probe_fit import read_probes
        from ..thermal_addon.scene.anomaly_markers import clear_anomalies
        from ..thermal_addon.scene.calibration import load_probes
        from ..thermal_addon.scene.projectors import projectors, set_display
        from ..thermal_addon.scene.properties import set_panel_bake_settings
        from ..thermal_addon.scene.survey_objects import bake_ids, replaced, survey_ids
        from ..thermal_addon.scene.transaction import settings_kept
        from ..thermal_addon.survey.schema import load_survey

        settings = context.scene.thermal
        first = not projectors(context.scene)  # the panel's bake settings are the user's after the first run

        def job(progress):
            from ..thermal_addon.app.bake_run import resolved_survey

            survey, _ = resolved_survey(load_survey(bpy.path.abspath(settings.survey_path)))  # 'auto' sized
            probes = read_probes(survey.probes) if survey.probes is not None else []  # a bad file stops here
            previous = survey_ids(context.scene)  # a run before this one, or Import COLMAP: replaced, not copied
            baked = bake_ids(previous)
            with replaced(previous + baked):
                data = survey_scene.load_survey_scene(survey, progress=progress)
            if baked:  # the anomalies were found on that bake
                clear_anomalies(context.scene)
            loaded = load_probes(context.scene, probes)  # the survey's [radiometry] probes, ready to fit
            if first:  # the survey's [bake] table becomes the scene's bake settings (the panel can change them)
                set_panel_bake_settings(settings, survey)
            settings.values_unit = "C" if survey.values in ("celsius", "kelvin") else "raw"
            for _, obj in data.views:
                set_display(obj.data, settings.projector_review, settings.display_min, settings.display_max)
            view_layer = context.view_layer
            view_layer.objects.active = data.target
            settings.last_result = f"{len(data.views)} projectors on {data.target.name}"
            missing = [r["image"] for r in data.rejected if r["kind"] == MISSING_THERMAL]
            if missing:  # left out, as `thermal bake` warns: the user must know which
                more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
                self.report({"WARNING"}, f"{len(missing)} COLMAP image(s) have no thermal image and got no projector: "
                                         f"{', '.join(missing[:5])}{more}")
            kept = "" if first else "; the Bake panel's settings were kept (they are the survey's on the first run)"
            with_probes = f" and {loaded} probes from {survey.probes.name}" if loaded else ""
            again = " (the cameras, points, mesh and projectors already in the scene were replaced)" if previous else ""
            if baked:
                again += "; the bake on the replaced mesh was removed with it: bake again"
            return f"Added {len(data.views)} thermal projectors{with_probes} for {survey.name}{again}{kept}"

        def as_it_was_if_refused(progress):  # a failed run changes nothing: datablocks, settings, selection
            with settings_kept(context.scene, context.view_layer):
                return job(progress)

        return run_with_progress(self, context, as_it_was_if_refused)


classes = (THERMAL_OT_add_projectors,)
