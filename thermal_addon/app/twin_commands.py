"""`report` and `export`: work on a baked twin (DIR/thermal_twin.blend) without baking again."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from ..base.errors import InputError
from ..inspection.validation import residual_file
from ..io import outputs
from ..io.json_files import read_json
from .requests import ExportRequest, ReportRequest

EXPORT_FORMATS = ("glb", "ifc", "csv")


def open_twin(folder) -> tuple:
    """Open DIR/thermal_twin.blend; returns (scene, target mesh)."""
    import bpy

    from ..scene.registration import ensure_registered
    from ..scene.review import REVIEW_MODIFIER

    ensure_registered()
    folder = Path(folder)
    outputs.require_complete(folder)
    blend = folder / "thermal_twin.blend"
    if not blend.is_file():
        raise InputError("no thermal_twin.blend here (bake into this folder first)", folder)
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blend))
    except RuntimeError as exc:
        raise InputError(f"could not be opened: {exc}", blend) from None
    scene = bpy.context.scene
    from ..scene.georeference import back_to_reconstruction

    back_to_reconstruction(scene)  # a georeferenced twin opens placed: its statistics are made as the bake's were
    targets = [o for o in scene.objects if o.type == "MESH" and REVIEW_MODIFIER in o.modifiers]
    if len(targets) != 1:
        raise InputError(f"expected one baked mesh (with the {REVIEW_MODIFIER!r} modifier), found {len(targets)}",
                         blend)
    return scene, targets[0]


@outputs.holds_output(lambda request: request.out or request.twin)
def run_report(request: ReportRequest) -> dict:
    """Statistics, anomalies and the report files again, e.g. after new thresholds in the survey."""
    from ..scene.report_from_scene import write_scene_report
    from .run_key import input_paths

    out = Path(request.out or request.twin)
    survey = None
    if request.survey:
        from ..survey.schema import load_survey

        survey = load_survey(request.survey)
    # the twin's own folder takes its report files again; any other must not hold the twin or the survey
    inputs = (input_paths(survey) if survey is not None else []) + (
        [Path(request.twin)] if out.resolve() != Path(request.twin).resolve() else [])
    outputs.check_output_folder(out, inputs)
    scene, target = open_twin(request.twin)
    if survey is not None:
        from ..scene.component_sources import apply_survey_settings

        apply_survey_settings(scene, survey)
    keep = _validation_of(Path(request.twin))
    with outputs.staged_outputs(out, whole_run=out.resolve() != Path(request.twin).resolve()) as stage:
        for name in keep.get("validation", {}).get("held_out", []):  # its pictures, for report.html
            picture = Path(request.twin) / residual_file(name)
            if picture.is_file():
                shutil.copyfile(picture, stage / picture.name)
        report = write_scene_report(scene, target, stage, keep)
    report["out"] = str(out)
    return report


def _validation_of(twin: Path) -> dict:
    """The `validation` section of a validate run's report.json, kept by `report` (it cannot redo it)."""
    try:
        old = json.loads((twin / "report.json").read_text())
    except (OSError, ValueError):
        return {}
    return {"validation": old["validation"]} if isinstance(old, dict) and "validation" in old else {}


def run_export(request: ExportRequest) -> dict:
    from ..report.html import write_components_csv
    from ..scene.bake_result import temperature_image
    from ..scene.deliverables import crs_extras, write_inspection_ifc
    from ..scene.georeference import placed_in_crs
    from ..scene.surface_sampling import image_values
    from ..scene.viewer_export import export_false_colour_glb

    if request.format not in EXPORT_FORMATS:
        raise InputError(f"--format must be one of {', '.join(EXPORT_FORMATS)}")
    outputs.require_complete(Path(request.twin))
    report_path = Path(request.twin) / "report.json"
    if not report_path.is_file():
        raise InputError("no report.json here (bake or report into this folder first)", Path(request.twin))
    report = read_json(report_path, what="twin's report.json")
    out = Path(request.out)
    outputs.refuse_replacing([out], request.force, kept_files(Path(request.twin), report))
    if request.format == "csv":
        write_components_csv(out, report)
        return {"out": str(out), "format": "csv"}

    scene, target = open_twin(request.twin)
    geo = report.get("georeference")
    with placed_in_crs(scene, geo):  # a georeferenced twin's GLB and IFC are in its CRS, as the bake's
        if request.format == "glb":
            image = temperature_image()
            if image is None:
                raise InputError("the twin has no temperature texture", Path(request.twin) / "thermal_twin.blend")
            vmin, vmax = report.get("value_range_2_98", (0.0, 1.0))
            export_false_colour_glb(out, target, image_values(image), vmin, vmax, target.data.uv_layers.active.name,
                                    crs_extras(geo))
            return {"out": str(out), "format": "glb"}
        return {"out": str(out), "format": "ifc", "what": write_inspection_ifc(out, target, report)}


def kept_files(twin: Path, report: dict) -> list[Path]:
    """What a command writing beside a twin must never replace: the files its bake wrote, and
    the inputs of the survey it names (where that survey still reads)."""
    from .run_key import input_paths

    kept = outputs.written_files(twin)
    named = report.get("survey")
    if named and Path(named).is_file():
        from ..survey.schema import load_survey

        try:
            kept += [Path(named), *input_paths(load_survey(named))]
        except InputError:  # a survey edited since into one that no longer reads: its file at least
            kept.append(Path(named))
    return kept
