"""The scene in a projected CRS: every top-level object parented to one empty, "Georeference",
whose matrix is the survey's similarity less the local offset (whole kilometres), so Blender's
float32 holds coordinates of at most a few kilometres and keeps millimetres.

Placing changes no object's own transform (each child keeps its matrix_basis, with an identity
parent inverse): taking the scene back to the reconstruction frame unparents them and nothing
has drifted. The float64 fit, the CRS and the offset are scene properties. Tools that compute in
the reconstruction frame (bakes, imports, profiles) refuse a placed scene in their poll() and
say so, rather than mixing two frames.
"""

from __future__ import annotations

import json
from contextlib import contextmanager

import bpy
import numpy as np

from ..geo.georeference import Similarity

ROOT_NAME = "Georeference"
ROOT_KEY = "thermal_georeference"  # marks the empty (a user's object named Georeference is not it)
CLIP_KEY = "thermal_clip_scale"  # on a camera's data: the factor its clip range was scaled by


def root(scene):
    for obj in scene.objects:
        if obj.get(ROOT_KEY) and obj.parent is None:
            return obj
    return None


def placed(scene) -> bool:
    return root(scene) is not None


NOT_IN_RECONSTRUCTION = ("The scene is placed in its CRS: Back to Reconstruction Frame (Survey panel) first, "
                         "then place it again")


def scene_matrix(geo: dict) -> np.ndarray:
    """The 4x4 (float64) from the reconstruction frame to the Blender frame: the fit, less the offset."""
    m = Similarity.from_matrix(geo["matrix"]).matrix()
    m[:3, 3] -= np.asarray(geo["local_offset"], np.float64)
    return m


def place(scene, geo: dict):
    """Parent the scene's top-level objects to a new Georeference empty posed by geo (the summary of
    georeference.GeoFit with its crs). A placed scene is taken back first."""
    from mathutils import Matrix

    if placed(scene):
        back_to_reconstruction(scene)
    m = scene_matrix(geo)
    scale = float(Similarity.from_matrix(geo["matrix"]).scale)
    empty = bpy.data.objects.new(ROOT_NAME, None)
    empty[ROOT_KEY] = geo["crs"]
    empty.empty_display_type = "ARROWS"
    scene.collection.objects.link(empty)
    empty.matrix_world = Matrix(m.tolist())
    for obj in list(scene.objects):
        if obj.parent is None and obj is not empty:
            obj.parent = empty
            obj.matrix_parent_inverse.identity()
        if obj.type == "CAMERA" and CLIP_KEY not in obj.data:
            # clip distances are in world units, which the scale changes (the legend in front of the
            # review camera is placed from clip_start, and stays in front)
            obj.data[CLIP_KEY] = scale
            obj.data.clip_start *= scale
            obj.data.clip_end *= scale
    _update(scene)
    s = scene.thermal
    s.georeference_json = json.dumps(geo)
    s.georeference_crs = geo["crs"]
    s.georeference_offset = [int(round(v)) for v in geo["local_offset"]]
    return empty


def back_to_reconstruction(scene):
    """Unparent the Georeference empty's children (their transforms are the reconstruction frame's),
    undo the cameras' clip scale and remove the empty; the fit stays in the scene properties."""
    empty = root(scene)
    if empty is None:
        return
    for obj in list(empty.children):
        obj.parent = None
    for obj in scene.objects:
        if obj.type == "CAMERA" and CLIP_KEY in obj.data:
            scale = obj.data[CLIP_KEY]
            obj.data.clip_start /= scale
            obj.data.clip_end /= scale
            del obj.data[CLIP_KEY]
    bpy.data.objects.remove(empty)
    _update(scene)


def _update(scene):
    """matrix_world is evaluated lazily: make it current for whatever reads it next (exporters)."""
    for layer in scene.view_layers:
        layer.update()


@contextmanager
def placed_in_crs(scene, geo: dict | None):
    """The scene placed by geo during the block, then taken back (a no-op for geo None, or for a
    scene placed already): the deliverables and the saved .blend of a georeferenced bake."""
    if geo is None or placed(scene):
        yield
        return
    previous = (scene.thermal.georeference_json, scene.thermal.georeference_crs,
                tuple(scene.thermal.georeference_offset))
    place(scene, geo)
    try:
        yield
    finally:
        back_to_reconstruction(scene)
        s = scene.thermal
        s.georeference_json, s.georeference_crs, s.georeference_offset = previous
