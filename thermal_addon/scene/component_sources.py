"""Tagging the survey mesh by the survey's [components] source, then applying its settings."""

from __future__ import annotations

import numpy as np

from ..base.errors import InputError
from ..inspection.components import ATTRIBUTE, apply_settings
from . import components as table


def tag_before_join(scene, survey, meshes):
    """source = "objects": one component per imported object (must run before they are joined)."""
    if survey.component_source == "objects":
        table.tag_by_object(scene, meshes)


def tag_after_join(scene, survey, target) -> list[str]:
    """The other sources, on the single baked object; then [components] settings on every row.
    Returns notes for the user: what was chosen where the survey left it open."""
    source = survey.component_source
    notes = []
    if source == "materials":
        if not table.tag_by_material(scene, [target]):
            # a photogrammetry mesh (PLY, STL, an OBJ without .mtl) has none: the whole mesh is one component
            name = survey.mesh.stem
            row = table.ensure_component(scene, name)
            table.set_face_ids(target.data, np.full(len(target.data.polygons), row.id, np.int32))
            notes.append(f"{survey.mesh}: the mesh has no materials, so it is one component, {name!r} "
                         "([components] source = 'materials'; give the mesh materials, or another source, "
                         "for components per part)")
    elif source == "face_attribute":
        if ATTRIBUTE not in target.data.attributes:
            raise InputError(f"[components] source = 'face_attribute', but the mesh has no {ATTRIBUTE!r} "
                             "face attribute", survey.mesh)
        ids = sorted(set(table.face_ids(target.data).tolist()) - {0})
        for cid in ids:
            table.ensure_component_id(scene, cid)
    elif source == "ifc":
        from .ifc_import import import_ifc, tag_by_nearest_element

        if survey.ifc is None:
            raise InputError("[components] source = 'ifc' needs [components] ifc = \"model.ifc\"", survey.path)
        tag_by_nearest_element(scene, target, import_ifc(survey.ifc))
        scene.thermal.ifc_path = str(survey.ifc)
    elif source in ("classification", "boxes"):
        raise InputError(f"[components] source = '{source}' tags the points of a point twin, not a mesh "
                         "([bake] target = 'points')", survey.path)
    apply_survey_settings(scene, survey)
    return notes


def apply_survey_settings(scene, survey):
    names = {row.name for row in table.table(scene)}
    unknown = sorted(set(survey.component_settings) - names)
    if unknown:
        raise InputError(f"[components.{unknown[0]}]: no component of that name (components: "
                         f"{', '.join(sorted(names)) or 'none'})", survey.path)
    if survey.air_temperature_c is not None:
        scene.thermal.air_temperature_c = survey.air_temperature_c
    scene.thermal.min_anomaly_area = survey.min_anomaly_area_m2
    scene.thermal.boundary_margin = survey.boundary_margin_m
    scene.thermal.extremes_min_views = survey.extremes_min_views
    for row, record in zip(table.table(scene), table.records(scene, float("nan"))):
        try:
            table.store_settings(row, apply_settings(record, survey.component_defaults, survey.component_settings))
        except InputError as exc:
            raise InputError(str(exc), survey.path) from None
