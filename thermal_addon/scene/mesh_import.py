"""Import a mesh (PLY, OBJ, GLB/GLTF, STL) with Blender's own importers, all or nothing.

File coordinates are taken as they are: the mesh lives in the reconstruction frame, so no axis
conversion is applied (OBJ/PLY/STL importers get forward Y / up Z, which is the identity; glTF
always converts Y-up to Z-up, which we undo). UV maps, materials and object or group names are
kept; they become components later.
"""

from pathlib import Path

import bpy
from mathutils import Matrix

from ..base.errors import InputError
from .collections import kind_collection
from .selection import selected_objects
from .transaction import new_ids_since, remove_ids, snapshot_ids

FORMATS = {".obj": "obj", ".ply": "ply", ".stl": "stl", ".glb": "gltf", ".gltf": "gltf"}
# glTF's importer maps file (x, y, z) to Blender (x, -z, y); this matrix maps it back.
_GLTF_TO_FILE = Matrix(((1, 0, 0, 0), (0, 0, 1, 0), (0, -1, 0, 0), (0, 0, 0, 1)))


def _run_importer(kind: str, path: Path, split: bool):
    if kind == "obj":
        return bpy.ops.wm.obj_import(
            filepath=str(path), forward_axis="Y", up_axis="Z", use_split_objects=split, use_split_groups=split
        )
    if kind == "ply":
        return bpy.ops.wm.ply_import(filepath=str(path), forward_axis="Y", up_axis="Z")
    if kind == "stl":
        return bpy.ops.wm.stl_import(filepath=str(path), forward_axis="Y", up_axis="Z")
    return bpy.ops.import_scene.gltf(filepath=str(path))


def import_mesh(path, collection_name="Mesh", split=True):
    """Import a mesh file; returns the new mesh objects. InputError (nothing left behind) on failure.

    split=True makes one object per OBJ object/group (components by object); split=False keeps
    one object whose materials name the components (one UV atlas, one baked texture).
    """
    path = Path(path)
    kind = FORMATS.get(path.suffix.lower())
    if kind is None:
        raise InputError(f"unsupported mesh format {path.suffix!r} (use {', '.join(sorted(FORMATS))})", path)
    if not path.is_file():
        raise InputError("mesh file not found", path)
    if path.stat().st_size == 0:
        raise InputError("mesh file is empty", path)
    before = snapshot_ids()
    selected = selected_objects()
    try:
        result = _run_importer(kind, path, split)
        created = new_ids_since(before)
        objects = [i for i in created if isinstance(i, bpy.types.Object)]
        meshes = [o for o in objects if o.type == "MESH" and len(o.data.polygons) > 0]
        if "FINISHED" not in result or not meshes:
            raise InputError("no mesh faces could be read (corrupt or not a mesh file)", path)
        if kind == "gltf":
            for obj in objects:
                if obj.parent is None:
                    obj.matrix_world = _GLTF_TO_FILE @ obj.matrix_world
        target = kind_collection(collection_name)
        for obj in objects:
            for coll in list(obj.users_collection):
                coll.objects.unlink(obj)
            target.objects.link(obj)
            obj["thermal_source"] = str(path)
        return meshes
    except InputError:
        remove_ids(new_ids_since(before))
        raise
    except Exception as exc:  # Blender's importers raise RuntimeError with their report text
        remove_ids(new_ids_since(before))
        raise InputError(f"could not be imported: {str(exc).strip()}", path) from exc
    finally:
        for o in selected:
            if o.name in bpy.context.view_layer.objects:
                o.select_set(True)
