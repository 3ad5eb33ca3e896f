"""Collections per kind of object ("Reconstruction" > "Cameras", "Points", "Projectors", ...)."""

import bpy

ROOT = "Reconstruction"


def ensure_collection(name: str, parent=None, txn=None):
    """The child collection `name` of `parent` (the scene's root collection by default), made if missing."""
    scene = bpy.context.scene
    parent = parent or scene.collection
    for child in parent.children:
        if child.name == name or child.name.split(".")[0] == name and child.get("thermal_kind") == name:
            return child
    coll = bpy.data.collections.new(name)
    coll["thermal_kind"] = name
    parent.children.link(coll)
    if txn is not None:
        txn.track(coll)
    return coll


def reconstruction_collection(txn=None):
    return ensure_collection(ROOT, txn=txn)


def kind_collection(kind: str, txn=None):
    return ensure_collection(kind, reconstruction_collection(txn), txn=txn)
