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


# --- settings: what a failed job must put back besides datablocks ------------------------------------


def group_state(struct) -> dict:
    """Every writable value of a PropertyGroup, nested groups and collections included; datablocks
    are kept as references (a failed job renames or removes only what it made)."""
    state = {}
    for prop in struct.bl_rna.properties:
        key = prop.identifier
        if key == "rna_type":
            continue
        value = getattr(struct, key)
        if prop.type == "COLLECTION":
            state[key] = [group_state(item) for item in value]
        elif prop.type == "POINTER" and not isinstance(value, bpy.types.ID) and value is not None:
            state[key] = group_state(value)
        elif not prop.is_readonly:
            state[key] = tuple(value) if getattr(prop, "is_array", False) else value
    return state


def restore_group(struct, state: dict):
    """Put back what group_state() saved, setting only the values that differ (each set runs the
    property's update callback, which may rebuild shaders)."""
    for prop in struct.bl_rna.properties:
        key = prop.identifier
        if key not in state:
            continue
        saved = state[key]
        if prop.type == "COLLECTION":
            items = getattr(struct, key)
            if not _same([group_state(item) for item in items], saved):
                items.clear()
                for item_state in saved:
                    restore_group(items.add(), item_state)
        elif isinstance(saved, dict):
            restore_group(getattr(struct, key), saved)
        else:
            current = getattr(struct, key)
            if not _same(tuple(current) if isinstance(saved, tuple) else current, saved):
                setattr(struct, key, saved)


def _same(a, b) -> bool:
    """Equality in which NaN equals NaN: several settings mean 'none given' by NaN."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return a == b


@contextlib.contextmanager
def settings_kept(scene, view_layer):
    """Context for a job that changes the scene's thermal settings (the component table, probes,
    the panels' values) and the selection as it goes: when it raises, they are put back as they
    were, so a refused run changes nothing the user set."""
    state = group_state(scene.thermal)
    active = view_layer.objects.active
    selected = [o for o in view_layer.objects if o.select_get()]
    try:
        yield
    except BaseException:
        restore_group(scene.thermal, state)
        for o in view_layer.objects:
            o.select_set(False)
        for o in selected:
            try:
                o.select_set(True)
            except ReferenceError:
                pass
        try:
            view_layer.objects.active = active
        except ReferenceError:
            view_layer.objects.active = None
        raise
