"""Components on a point cloud: from its classification field (LAS classes; a PLY `classification`
property, as CloudCompare writes it) or from a CSV of boxes, with the survey's [components]
settings over them, as faces get theirs on a mesh.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .components import UNTAGGED, Component, apply_settings, distinct_colour, guess_type
from .errors import InputError

CLASS_FIELDS = ("classification", "scalar_Classification", "class")
# ASPRS LAS 1.4 standard point classes (R15): the component names of a classified cloud
ASPRS_CLASSES = {0: "never_classified", 1: "unclassified", 2: "ground", 3: "low_vegetation",
                 4: "medium_vegetation", 5: "high_vegetation", 6: "building", 7: "low_point", 9: "water",
                 10: "rail", 11: "road_surface", 13: "wire_guard", 14: "wire_conductor", 15: "transmission_tower",
                 16: "wire_connector", 17: "bridge_deck", 18: "high_noise"}
BOX_COLUMNS = ("name", "xmin", "ymin", "zmin", "xmax", "ymax", "zmax")


def point_components(cloud, survey) -> tuple[np.ndarray, list[Component]]:
    """(component id per point, the components) from [components] source: 'classification' or
    'boxes'; any other source (a mesh's) leaves the points untagged."""
    if survey.component_source == "classification":
        ids, names = _from_classes(cloud, survey)
    elif survey.component_source == "boxes":
        ids, names = _from_boxes(cloud, survey)
    else:
        return np.zeros(len(cloud), np.int64), []
    unknown = sorted(set(survey.component_settings) - set(names))
    if unknown:
        raise InputError(f"[components.{unknown[0]}] names no component of this cloud (it has "
                         f"{', '.join(names) or 'none'})", survey.path)
    components = [apply_settings(Component(k + 1, name, guess_type(name), colour=distinct_colour(k)),
                                 survey.component_defaults, survey.component_settings)
                  for k, name in enumerate(names)]
    return ids, components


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
