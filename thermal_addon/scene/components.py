"""The component table on the scene and the `thermal_component` face attribute on meshes.

Tagging writes component ids into the integer face attribute; the table row with that id says
what the component is. Rows are made on demand by name, so tagging twice by the same material or
object reuses the row (and its settings) instead of piling up duplicates.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..base.errors import InputError
from ..inspection.components import ATTRIBUTE, UNTAGGED, Component, distinct_colour, guess_type


def table(scene):
    return scene.thermal.components


def find_component(scene, name: str):
    for row in table(scene):
        if row.name == name:
            return row
    return None


def ensure_component(scene, name: str, type_: str | None = None):
    """The row called `name`, made (next free id, a distinct colour, a type guessed from the name) if missing."""
    row = find_component(scene, name)
    if row is not None:
        return row
    rows = table(scene)
    row = rows.add()
    row.name = name
    row.id = max([0, *(r.id for r in rows if r != row)]) + 1
    row.type = type_ or guess_type(name)
    row.colour = distinct_colour(row.id - 1)
    return row


def ensure_component_id(scene, cid: int):
    """The row with id `cid` (a mesh tagged elsewhere), made as "component_<id>" if missing."""
    for row in table(scene):
        if row.id == cid:
            return row
    row = table(scene).add()
    row.name, row.id, row.type, row.colour = f"component_{cid}", cid, "other", distinct_colour(cid - 1)
    return row


def remove_component(scene, index: int):
    """Remove a row; faces that had its id become untagged."""
    rows = table(scene)
    if not 0 <= index < len(rows):
        raise InputError(f"no component {index + 1}")
    cid = rows[index].id
    for mesh in bpy.data.meshes:
        if ATTRIBUTE in mesh.attributes:
            ids = face_ids(mesh)
            if (ids == cid).any():
                ids[ids == cid] = UNTAGGED
                set_face_ids(mesh, ids)
    rows.remove(index)


def face_ids(mesh) -> np.ndarray:
    ids = np.zeros(len(mesh.polygons), np.int32)
    attr = mesh.attributes.get(ATTRIBUTE)
    if attr is not None:
        attr.data.foreach_get("value", ids)
    return ids


def set_face_ids(mesh, ids: np.ndarray):
    attr = mesh.attributes.get(ATTRIBUTE)
    if attr is not None and (attr.domain != "FACE" or attr.data_type != "INT"):
        raise InputError(f"mesh {mesh.name!r} has a {ATTRIBUTE!r} attribute that is not an integer face attribute")
    if attr is None:
        attr = mesh.attributes.new(ATTRIBUTE, "INT", "FACE")
    attr.data.foreach_set("value", np.asarray(ids, np.int32))
    mesh.update()


def tag_faces(obj, faces: np.ndarray, row) -> int:
    """Faces (bool mask or indices) of obj -> component row; returns how many faces were tagged."""
    ids = face_ids(obj.data)
    sel = np.zeros(len(ids), bool)
    sel[faces] = True
    ids[sel] = row.id
    set_face_ids(obj.data, ids)
    return int(sel.sum())


def selected_faces(obj) -> np.ndarray:
    sel = np.zeros(len(obj.data.polygons), bool)
    obj.data.polygons.foreach_get("select", sel)
    return sel


def tag_by_material(scene, objects) -> list[str]:
    """Every material becomes a component; its faces get that component's id."""
    names = []
    for obj in objects:
        mesh = obj.data
        slot_of_face = np.zeros(len(mesh.polygons), np.int32)
        mesh.polygons.foreach_get("material_index", slot_of_face)
        ids = face_ids(mesh)
        for i, slot in enumerate(obj.material_slots):
            if slot.material is None:
                continue
            row = ensure_component(scene, slot.material.name)
            ids[slot_of_face == i] = row.id
            names.append(row.name)
        set_face_ids(mesh, ids)
    return list(dict.fromkeys(names))


def tag_by_object(scene, objects) -> list[str]:
    """Every object becomes a component (IFC elements keep their GlobalId and class)."""
    names = []
    for obj in objects:
        row = ensure_component(scene, obj.name, obj.get("ifc_type"))
        if obj.get("ifc_guid"):
            row.ifc_guid = obj["ifc_guid"]
            row.ifc_class = obj.get("ifc_class", "")
        set_face_ids(obj.data, np.full(len(obj.data.polygons), row.id, np.int32))
        names.append(row.name)
    return names


def obj_groups(path: Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Face centroids, group names and the group index of every face of an OBJ file (`g` lines;
    faces before any group are in "default")."""
    verts, centroids, group_of_face, groups = [], [], [], {}
    current = groups.setdefault("default", 0)
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("v "):
                    verts.append([float(x) for x in line.split()[1:4]])
                elif line.startswith("g ") or line.strip() == "g":
                    name = line[1:].strip() or "default"
                    current = groups.setdefault(name, len(groups))
                elif line.startswith("f "):
                    idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                    idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                    centroids.append(np.mean([verts[i] for i in idx], axis=0))
                    group_of_face.append(current)
    except (OSError, ValueError, IndexError) as exc:
        raise InputError(f"could not read OBJ groups: {exc}", path) from None
    names = sorted(groups, key=groups.get)
    return np.array(centroids).reshape(-1, 3), names, np.array(group_of_face, np.int64)


def tag_by_obj_groups(scene, obj, path) -> list[str]:
    """Faces of obj (imported from `path` as one object) -> one component per OBJ group.

    Faces are matched by their centroids, so this works whatever order the importer kept;
    a mesh that is not that file (or was edited since) is refused instead of mis-tagged.
    """
    path = Path(path)
    centroids, names, group_of_face = obj_groups(path)
    mesh = obj.data
    if len(centroids) != len(mesh.polygons):
        raise InputError(f"{obj.name!r} has {len(mesh.polygons)} faces, the OBJ file {len(centroids)}", path)
    ours = np.empty(len(mesh.polygons) * 3)
    mesh.polygons.foreach_get("center", ours)
    ours = ours.reshape(-1, 3)
    order_file = np.lexsort(np.round(centroids, 5).T[::-1])
    order_ours = np.lexsort(np.round(ours, 5).T[::-1])
    if not np.allclose(centroids[order_file], ours[order_ours], atol=1e-4):
        raise InputError(f"the faces of {obj.name!r} are not the faces of this OBJ file", path)
    group_of_ours = np.empty(len(ours), np.int64)
    group_of_ours[order_ours] = group_of_face[order_file]
    ids = face_ids(mesh)
    used = []
    for g, name in enumerate(names):
        faces = group_of_ours == g
        if faces.any():
            row = ensure_component(scene, name)
            ids[faces] = row.id
            used.append(row.name)
    set_face_ids(mesh, ids)
    return used


def records(scene, air_temperature_c: float | None = None) -> list[Component]:
    """The table as plain records for statistics, anomalies and the report."""
    out = []
    air = scene.thermal.air_temperature_c if air_temperature_c is None else air_temperature_c
    for row in table(scene):
        reflected = row.reflected_c if row.use_reflected else (air if np.isfinite(air) else None)
        rel, absolute = row.anomaly_mode == "RELATIVE", row.anomaly_mode == "ABSOLUTE"
        out.append(Component(
            id=row.id, name=row.name, type=row.type, emissivity=row.emissivity, reflected_c=reflected,
            warm_delta_c=row.warm_c if rel else None, cold_delta_c=row.cold_c if rel else None,
            warm_above_c=row.warm_c if absolute else None, cold_below_c=row.cold_c if absolute else None,
            colour=tuple(row.colour), ifc_guid=row.ifc_guid, ifc_class=row.ifc_class))
    return out


def store_settings(row, component: Component):
    """A record's settings (from the survey) into a table row."""
    row.type = component.type  # validated against TYPES (the row's enum items)
    row.emissivity = component.emissivity
    row.use_reflected = component.reflected_c is not None
    if component.reflected_c is not None:
        row.reflected_c = component.reflected_c
    if component.warm_above_c is not None or component.cold_below_c is not None:
        row.anomaly_mode = "ABSOLUTE"
        row.warm_c = component.warm_above_c if component.warm_above_c is not None else 1e9
        row.cold_c = component.cold_below_c if component.cold_below_c is not None else -1e9
    elif component.warm_delta_c is None and component.cold_delta_c is None:
        row.anomaly_mode = "OFF"
    else:
        row.anomaly_mode = "RELATIVE"
        row.warm_c = component.warm_delta_c if component.warm_delta_c is not None else 1e9
        row.cold_c = component.cold_delta_c if component.cold_delta_c is not None else 1e9
