"""IFC elements in the scene: one object per IfcElement, and tagging a survey mesh by them.

The elements are the design model: they are kept as wireframe references that never render
(so they cannot occlude a bake), and the reality-capture mesh is tagged face by face with the
element nearest to each face (within a distance), keeping the element's GlobalId on the component.
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils.bvhtree import BVHTree

from ..base.errors import InputError
from ..report.ifc import read_elements
from .collections import kind_collection
from .components import ensure_component, face_ids, set_face_ids
from .mesh_arrays import fill_triangles
from .transaction import atomic

COLLECTION = "IFC Elements"


def import_ifc(path) -> list:
    """Objects (mesh data in world metres) for every IfcElement of the file; all or nothing."""
    elements = read_elements(path)
    objects = []
    with atomic() as txn:
        coll = kind_collection(COLLECTION, txn)
        for el in elements:
            mesh = bpy.data.meshes.new(el.name)
            txn.track(mesh)
            fill_triangles(mesh, el.vertices, el.triangles)
            mesh.validate()
            obj = bpy.data.objects.new(el.name, mesh)
            txn.track(obj)
            obj["ifc_guid"], obj["ifc_class"], obj["ifc_type"] = el.guid, el.ifc_class, el.type
            obj.display_type = "WIRE"
            obj.hide_render = True  # a reference, never an occluder in a bake
            coll.objects.link(obj)
            objects.append(obj)
    return objects


def _tree(elements):
    verts, polys, owner = [], [], []
    offset = 0
    for k, obj in enumerate(elements):
        m = obj.matrix_world
        verts.extend(m @ v.co for v in obj.data.vertices)
        for p in obj.data.polygons:
            polys.append([offset + i for i in p.vertices])
            owner.append(k)
        offset += len(obj.data.vertices)
    return BVHTree.FromPolygons(verts, polys), np.array(owner)


def tag_by_nearest_element(scene, target, elements, max_distance: float = 0.25) -> dict:
    """Each face of target -> the component of the IFC element nearest its centre (within
    max_distance metres; farther faces stay as they were). Returns {component: faces}."""
    if not elements:
        raise InputError("there are no IFC elements to tag from")
    tree, owner = _tree(elements)
    rows = []  # (id, name): references to collection items go stale when the collection grows
    for obj in elements:
        row = ensure_component(scene, obj.name, obj.get("ifc_type"))
        row.ifc_guid, row.ifc_class = obj.get("ifc_guid", ""), obj.get("ifc_class", "")
        rows.append((row.id, row.name))
    mesh = target.data
    centres = np.empty(len(mesh.polygons) * 3)
    mesh.polygons.foreach_get("center", centres)
    centres = centres.reshape(-1, 3) @ np.array(target.matrix_world)[:3, :3].T + np.array(target.matrix_world)[:3, 3]
    ids = face_ids(mesh)
    counts = {}
    for f, c in enumerate(centres):
        hit = tree.find_nearest(c.tolist(), max_distance)
        if hit[2] is None:
            continue
        cid, name = rows[owner[hit[2]]]
        ids[f] = cid
        counts[name] = counts.get(name, 0) + 1
    set_face_ids(mesh, ids)
    return counts
