"""Components on a point cloud: from its classification field (LAS classes; a PLY `classification`
property, as CloudCompare writes it), from a CSV of boxes, or from the nearest surface of a mesh
(its materials) or of an IFC model (its elements), with the survey's [components] settings over
them, as faces get theirs on a mesh.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..base.errors import InputError
from ..inspection.components import UNTAGGED, Component, apply_settings, distinct_colour, guess_type

CLASS_FIELDS = ("classification", "scalar_Classification", "class")
# ASPRS LAS 1.4 standard point classes (R15): the component names of a classified cloud
ASPRS_CLASSES = {0: "never_classified", 1: "unclassified", 2: "ground", 3: "low_vegetation",
                 4: "medium_vegetation", 5: "high_vegetation", 6: "building", 7: "low_point", 9: "water",
                 10: "rail", 11: "road_surface", 13: "wire_guard", 14: "wire_conductor", 15: "transmission_tower",
                 16: "wire_connector", 17: "bridge_deck", 18: "high_noise"}
BOX_COLUMNS = ("name", "xmin", "ymin", "zmin", "xmax", "ymax", "zmax")
NEAREST_MAX_M = 0.25  # a point farther than this from every surface stays untagged (the mesh rule)
SURFACE_SAMPLES_PER_M2 = 2500  # the surfaces are sampled every ~2 cm; a point takes the nearest sample's label


def point_components(cloud, survey) -> tuple[np.ndarray, list[Component]]:
    """(component id per point, the components) from [components] source: 'classification' or
    'boxes'; any other source (a mesh's) leaves the points untagged."""
    extra = {}
    if survey.component_source == "classification":
        ids, names = _from_classes(cloud, survey)
    elif survey.component_source == "boxes":
        ids, names = _from_boxes(cloud, survey)
    elif survey.component_source == "ifc":
        ids, names, extra = _from_ifc(cloud, survey)
    elif survey.component_source == "materials" and survey.mesh is not None:
        ids, names = _from_mesh_materials(cloud, survey)
    else:
        return np.zeros(len(cloud), np.int64), []
    unknown = sorted(set(survey.component_settings) - set(names))
    if unknown:
        raise InputError(f"[components.{unknown[0]}] names no component of this cloud (it has "
                         f"{', '.join(names) or 'none'})", survey.path)
    components = [apply_settings(Component(k + 1, name, extra.get(name, {}).get("type", guess_type(name)),
                                           colour=distinct_colour(k),
                                           ifc_guid=extra.get(name, {}).get("guid", ""),
                                           ifc_class=extra.get(name, {}).get("class", "")),
                                 survey.component_defaults, survey.component_settings)
                  for k, name in enumerate(names)]
    return ids, components


def nearest_surface_labels(points: np.ndarray, surfaces: list, max_distance: float = NEAREST_MAX_M) -> np.ndarray:
    """Per point, 1 + the index of the nearest of `surfaces` ((vertices, triangles) each), 0 beyond
    max_distance. The surfaces are sampled (seeded, area-weighted, SURFACE_SAMPLES_PER_M2) and each
    point takes its nearest sample's surface: within a couple of centimetres of the exact nearest
    face, which is what labelling needs (an exact point-to-triangle search over millions of
    points would need a spatial index the extension does not bundle)."""
    import cv2
    import trimesh

    samples, labels = [], []
    for k, (vertices, triangles) in enumerate(surfaces):
        mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(triangles, np.int64), process=False)
        count = max(int(mesh.area * SURFACE_SAMPLES_PER_M2), len(mesh.vertices), 1)
        found, _ = trimesh.sample.sample_surface(mesh, count, seed=k)
        samples += [found, mesh.vertices]
        labels += [np.full(len(found) + len(mesh.vertices), k + 1, np.int64)]
    samples = np.concatenate(samples)
    centre = samples.mean(axis=0)
    index = cv2.flann_Index(np.ascontiguousarray(samples - centre, np.float32), {"algorithm": 4, "leaf_max_size": 10})
    idx, dist2 = index.knnSearch(np.ascontiguousarray(points - centre, np.float32), 1, params={"checks": -1})
    out = np.concatenate(labels)[idx[:, 0]]
    out[np.sqrt(np.maximum(dist2[:, 0], 0)) > max_distance] = UNTAGGED
    return out


def _from_mesh_materials(cloud, survey):
    import trimesh

    try:
        scene = trimesh.load(str(survey.mesh), force="scene", group_material=True, process=False)
    except Exception as exc:  # trimesh raises many kinds on files it cannot parse
        raise InputError(f"cannot read the mesh for the points' components ({exc})", survey.mesh) from None
    parts = [(name, g) for name, g in scene.geometry.items() if hasattr(g, "faces") and len(g.faces)]
    if not parts:
        raise InputError("[components] source = 'materials': the mesh has no faces to take components from",
                         survey.mesh)
    surfaces = []
    for name, geometry in parts:
        transform = scene.graph.get(name)[0] if name in scene.graph.nodes else np.eye(4)
        vertices = trimesh.transformations.transform_points(geometry.vertices, transform)
        surfaces.append((vertices, geometry.faces))
    return nearest_surface_labels(cloud.xyz, surfaces), [name for name, _ in parts]


def _from_ifc(cloud, survey):
    from ..report.ifc import read_elements

    if survey.ifc is None:
        raise InputError("[components] source = 'ifc' needs [components] ifc = \"model.ifc\"", survey.path)
    elements = read_elements(survey.ifc)
    names, extra = [], {}
    for e in elements:  # an element's name, made unique by its GlobalId when two share it
        name = e.name if e.name not in names else f"{e.name} {e.guid}"
        names.append(name)
        extra[name] = {"type": e.type, "guid": e.guid, "class": e.ifc_class}
    ids = nearest_surface_labels(cloud.xyz, [(e.vertices, e.triangles) for e in elements])
    return ids, names, extra


def _from_classes(cloud, survey):
    field = next((f for f in CLASS_FIELDS if f in cloud.attributes), None)
    if field is None:
        raise InputError("[components] source = 'classification', but the cloud has no classification field "
                         f"({', '.join(CLASS_FIELDS)})", cloud.path)
    codes = np.asarray(cloud.attributes[field]).astype(np.int64)
    named = {int(v["class"]): name for name, v in survey.component_settings.items() if "class" in v}
    present = np.unique(codes)
    names = [named.get(int(c), ASPRS_CLASSES.get(int(c), f"class_{int(c)}")) for c in present]
    lookup = np.zeros(int(present.max()) + 1, np.int64)
    lookup[present] = np.arange(1, len(present) + 1)
    return lookup[codes], names


def _from_boxes(cloud, survey):
    path = survey.component_boxes
    if path is None:
        raise InputError("[components] source = 'boxes' needs [components] boxes = \"boxes.csv\"", survey.path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the boxes ({exc})", path) from None
    names, boxes = [], []
    for line, row in enumerate(rows, start=2):
        try:
            lo = np.array([float(row[k]) for k in BOX_COLUMNS[1:4]])
            hi = np.array([float(row[k]) for k in BOX_COLUMNS[4:]])
            name = row["name"].strip()
        except (KeyError, TypeError, ValueError, AttributeError):
            raise InputError(f"line {line}: a box needs {', '.join(BOX_COLUMNS)} (numbers but the name)",
                             Path(path)) from None
        if not name or np.any(hi < lo):
            raise InputError(f"line {line}: a box needs a name and min <= max", Path(path))
        if name not in names:
            names.append(name)
        boxes.append((names.index(name) + 1, lo, hi))
    ids = np.full(len(cloud), UNTAGGED, np.int64)
    for cid, lo, hi in reversed(boxes):  # the first box that holds a point wins
        inside = np.all((cloud.xyz >= lo) & (cloud.xyz <= hi), axis=1)
        ids[inside] = cid
    return ids, names
