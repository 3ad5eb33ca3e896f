"""All-or-nothing scene changes: an import that fails leaves nothing half made.

Every datablock a job creates goes through `track()`; when the job raises, they are removed in
reverse order, so the file is as it was before the job started.
"""

import contextlib

import bpy

# bpy.data collections by the type of ID they hold, for removal.
_COLLECTIONS = (
    (bpy.types.Object, "objects"),
    (bpy.types.Camera, "cameras"),
    (bpy.types.Light, "lights"),
    (bpy.types.Mesh, "meshes"),
    (bpy.types.PointCloud, "pointclouds"),
    (bpy.types.Material, "materials"),
    (bpy.types.Image, "images"),
    (bpy.types.NodeTree, "node_groups"),
    (bpy.types.Collection, "collections"),
    (bpy.types.Texture, "textures"),
)

_ALL_KINDS = ("objects", "cameras", "lights", "meshes", "materials", "images", "node_groups", "collections")


class Transaction:
    def __init__(self):
        self.created = []

    def track(self, idblock):
        self.created.append(idblock)
        return idblock

    def rollback(self):
        remove_ids(self.created)
        self.created.clear()


def remove_ids(ids):
    """Remove these datablocks: objects first, then their data (so nothing is still in use when it
    goes), each group newest first; ones already gone are skipped."""
    ids = list(ids)
    objects = [i for i in ids if isinstance(i, bpy.types.Object)]
    others = [i for i in ids if not isinstance(i, bpy.types.Object)]
    for idblock in objects[::-1] + others[::-1]:
        _remove(idblock)


def _remove(idblock):
    try:
        name = idblock.name  # raises ReferenceError when already gone
    except ReferenceError:
        return
    for cls, attr in _COLLECTIONS:
        if isinstance(idblock, cls):
            getattr(bpy.data, attr).remove(idblock)
            return
    raise TypeError(f"cannot remove {name!r} of type {type(idblock).__name__}")


@contextlib.contextmanager
def atomic():
    """Context: yields a Transaction; on any exception, everything tracked is removed."""
    txn = Transaction()
    try:
        yield txn
    except BaseException:
        txn.rollback()
        raise


def snapshot_ids() -> dict:
    """Pointers of every datablock of the kinds an importer may create (for foreign importers)."""
    return {kind: {id_.as_pointer() for id_ in getattr(bpy.data, kind)} for kind in _ALL_KINDS}


def new_ids_since(before: dict) -> list:
    created = []
    for kind in _ALL_KINDS:
        old = before[kind]
        created.extend(id_ for id_ in getattr(bpy.data, kind) if id_.as_pointer() not in old)
    return created
