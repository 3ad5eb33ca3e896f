"""Viewer export: a GLB of the baked mesh wearing its false-colour texture (float data stays in EXR).

The export works on a temporary copy of the target with its own material, so the user's object,
materials and images are never touched; the copy and everything made for it are removed after.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..io.colormaps import false_colour
from ..io.outputs import atomic_path
from .false_colour import scene_colormap
from .materials import emit, node_material, uv_texture
from .selection import select_only, selected_objects


def export_false_colour_glb(path, target, values: np.ndarray, vmin: float, vmax: float, uv_name: str,
                            extras: dict | None = None):
    """values: the temperature texture (Blender row order, NaN unseen, shown grey); extras: the
    node's glTF extras (a georeferenced twin: its CRS and the local offset its coordinates lack)."""
    rgb = false_colour(values, vmin, vmax, scene_colormap())
    rgba = np.ones(values.shape + (4,), np.float32)
    rgba[..., :3] = rgb
    rgba[~np.isfinite(values), :3] = 0.5
    made = []
    selected = selected_objects()
    active = bpy.context.view_layer.objects.active
    try:
        image = bpy.data.images.new("Thermal False Colour", values.shape[1], values.shape[0], alpha=False)
        made.append(image)
        image.pixels.foreach_set(rgba.ravel())
        image.file_format = "PNG"
        image.pack()
        mat = node_material("Thermal False Colour")
        made.append(mat)
        emit(mat, uv_texture(mat, image, uv_name).outputs["Color"])
        mesh = target.data.copy()
        made.append(mesh)
        mesh.materials.clear()
        mesh.materials.append(mat)
        obj = bpy.data.objects.new(f"{target.name} thermal", mesh)
        made.insert(0, obj)
        obj.matrix_world = target.matrix_world
        for key, value in (extras or {}).items():
            obj[key] = value
        bpy.context.scene.collection.objects.link(obj)
        select_only([obj])
        with atomic_path(Path(path)) as tmp:
            bpy.ops.export_scene.gltf(filepath=str(tmp), export_format="GLB", use_selection=True,
                                      export_materials="EXPORT", export_apply=False, export_extras=bool(extras))
    finally:
        for idblock in made:
            collection = {bpy.types.Object: bpy.data.objects, bpy.types.Mesh: bpy.data.meshes,
                          bpy.types.Material: bpy.data.materials, bpy.types.Image: bpy.data.images}[type(idblock)]
            collection.remove(idblock)
        select_only(selected, active=active)
