"""A survey added to the open Blender scene, composed once: Add Thermal Projectors and New Survey
from Images both run it (a door only reports what it returns).

What the scene already holds of a survey (a run before this one, or Import COLMAP) is replaced,
not copied, and a bake made on the replaced mesh goes with it; a run that fails changes nothing
(datablocks, the scene's thermal settings, the selection). The survey's [bake] becomes the Bake
panel's settings on the first run only (after it, they are the user's).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class OpenedSurvey:
    summary: str  # the one line a door reports
    warnings: list = field(default_factory=list)
    target: object = None  # the mesh the projectors look at


def open_survey(scene, view_layer, survey_path: Path, progress=None, set_path: bool = False) -> OpenedSurvey:
    """The survey at survey_path (absolute) into the scene; set_path: also make it the scene's
    survey (New Survey; Add Thermal Projectors keeps the path as the user wrote it)."""
    from ..bake.pairing import MISSING_THERMAL
    from ..radiometry.probe_fit import read_probes
    from ..scene.anomaly_markers import clear_anomalies
    from ..scene.calibration import load_probes
    from ..scene.projectors import projectors, set_display
    from ..scene.properties import set_panel_bake_settings
    from ..scene.survey_objects import bake_ids, replaced, survey_ids
    from ..scene.transaction import settings_kept
    from ..survey.schema import load_survey
    from .bake_run import resolved_survey
    from .survey_scene import load_survey_scene

    settings = scene.thermal
    first = not projectors(scene)  # the panel's bake settings are the user's after the first run
    with settings_kept(scene, view_layer):  # a failed run changes nothing: datablocks, settings, selection
        survey, _ = resolved_survey(load_survey(survey_path))  # 'auto' sized
        probes = read_probes(survey.probes) if survey.probes is not None else []  # a bad file stops here
        previous = survey_ids(scene)  # a run before this one, or Import COLMAP: replaced, not copied
        baked = bake_ids(previous)
        with replaced(previous + baked):
            data = load_survey_scene(survey, progress=progress)
        if baked:  # the anomalies were found on that bake
            clear_anomalies(scene)
        loaded = load_probes(scene, probes)  # the survey's [radiometry] probes, ready to fit
        if set_path:
            settings.survey_path = str(survey_path)
        if first:  # the survey's [bake] table becomes the scene's bake settings (the panel can change them)
            set_panel_bake_settings(settings, survey)
        settings.values_unit = "C" if survey.values in ("celsius", "kelvin") else "raw"
        for _, obj in data.views:
            set_display(obj.data, settings.projector_review, settings.display_min, settings.display_max)
        view_layer.objects.active = data.target
        settings.last_result = f"{len(data.views)} projectors on {data.target.name}"
    warnings = []
    missing = [r["image"] for r in data.rejected if r["kind"] == MISSING_THERMAL]
    if missing:  # left out, as `thermal bake` warns: the user must know which
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        warnings.append(f"{len(missing)} COLMAP image(s) have no thermal image and got no projector: "
                        f"{', '.join(missing[:5])}{more}")
    kept = "" if first else "; the Bake panel's settings were kept (they are the survey's on the first run)"
    with_probes = f" and {loaded} probes from {survey.probes.name}" if loaded else ""
    again = " (the cameras, points, mesh and projectors already in the scene were replaced)" if previous else ""
    if baked:
        again += "; the bake on the replaced mesh was removed with it: bake again"
    return OpenedSurvey(f"Added {len(data.views)} thermal projectors{with_probes} for {survey.name}{again}{kept}",
                        warnings, data.target)
