"""What Add Thermal Projectors and Import COLMAP put in the scene (the objects of the Cameras,
Points, Projectors and Mesh collections, their data, the projectors' images and the mesh's
materials), so that a second run replaces them instead of adding copies with ".001" names; and
what a bake made on that mesh, which goes with it."""

import contextlib

import bpy

from .transaction import remove_ids

KINDS = ("Cameras", "Points", "Projectors", "Mesh")


def survey_ids(scene=None) -> list:
    """Every datablock of those collections' objects: object, data, a projector's image, a mesh's materials."""
    scene = scene or bpy.context.scene
    found, seen = [], set()

    def add(idblock):
        if idblock is not None and idblock.as_pointer() not in seen:
            seen.add(idblock.as_pointer())
            found.append(idblock)

    for coll in scene.collection.children_recursive:
        if coll.get("thermal_kind") not in KINDS:
            continue
        for obj in coll.objects:
            add(obj)
            add(obj.data)
            if obj.type == "LIGHT" and obj.data.thermal.is_projector:
                add(obj.data.thermal.image)
            if obj.type == "MESH":
                for material in obj.data.materials:
                    add(material)
    return found


@contextlib.contextmanager
def replaced(old: list):
    """Context for a run that makes these datablocks again: during it the old ones carry a
    " (replaced)" suffix, so the new ones take their names (and the components tagged from
    material names find theirs); after it they are removed, or, when the run fails, named back."""
    names = [(idblock, idblock.name) for idblock in old]
    for idblock, name in names:
        idblock.name = f"{name[:50]} (replaced)"
    try:
        yield
    except BaseException:
        for idblock, name in names:
            try:
                idblock.name = name
            except ReferenceError:
                pass
        raise
    remove_ids(old)


def bake_ids(old: list) -> list:
    """The bake results (temperature, degrees C and views textures, the review material) when `old`
    holds a mesh: they were baked on that mesh's UV map from the projectors replaced with it, and
    left behind they would pass for the new mesh's in the report and the statistics."""
    from .bake_result import BAKED_IMAGE, CELSIUS_IMAGE, VIEWS_IMAGE
    from .review import REVIEW_MATERIAL

    if not any(isinstance(idblock, bpy.types.Mesh) for idblock in old):
        return []
    images = [bpy.data.images.get(name) for name in (BAKED_IMAGE, CELSIUS_IMAGE, VIEWS_IMAGE)]
    return [i for i in images + [bpy.data.materials.get(REVIEW_MATERIAL)] if i is not None]
