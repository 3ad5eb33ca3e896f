"""Viewer export: a GLB of the baked mesh wearing its false-colour texture (float data stays in EXR).

The export works on a temporary copy of the target with its own material, so the user's object,
materials and images are never touched; the copy and everything made for it are removed after.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..io.colormaps import false_colour_bytes
from ..io.outputs import atomic_path, png_bytes
from .false_colour import scene_colormap
from .materials import emit, node_material, uv_texture
from .mesh_arrays import fill_triangles, triangle_uvs, world_triangles
from .selection import select_only, selected_objects

# a viewer's mesh: a dense surface's two million faces made a 214 MB GLB; 300,000 make about 32 MB
GLB_MAX_TRIANGLES = 300_000


def false_colour_png(values: np.ndarray, vmin: float, vmax: float, cmap: str) -> bytes:
    """The false colours of a texture (Blender row order, NaN grey) as the bytes of an RGB PNG."""
    return png_bytes(false_colour_bytes(np.asarray(values)[::-1], vmin, vmax, cmap, bgr=True))  # rows top-down


def _decimated_copy(target, uv_name: str, budget: int):
    """(a new mesh of the target decimated to `budget` triangles by vertex clustering, as
    report.html's page is (report.viewer.decimate), each corner keeping its UV, the triangles it
    had, the cell) or None when the target has no more than budget triangles."""
    from ..report.viewer import decimate

    target.data.calc_loop_triangles()
    if len(target.data.loop_triangles) <= budget:  # counted first: most twins go out whole, unread
        return None
    world, tris = world_triangles(target)
    inverse = np.linalg.inv(np.array(target.matrix_world, np.float64))
    local = world @ inverse[:3, :3].T + inverse[:3, 3]
    verts, faces, keep, cell = decimate(local, tris, budget)
    mesh = bpy.data.meshes.new(f"{target.data.name} decimated")
    fill_triangles(mesh, verts, faces)
    layer = mesh.uv_layers.new(name=uv_name)
    layer.data.foreach_set("uv", triangle_uvs(target, uv_name)[keep].astype(np.float32).ravel())
    return mesh, len(tris), cell


def export_false_colour_glb(path, target, values: np.ndarray, vmin: float, vmax: float, uv_name: str,
                            extras: dict | None = None, max_triangles: int = GLB_MAX_TRIANGLES) -> str:
    """values: the temperature texture (Blender row order, NaN unseen, shown grey); extras: the
    node's glTF extras (a georeferenced twin: its CRS and the local offset its coordinates lack).
    A mesh over max_triangles is decimated for the viewer (the texture and the EXRs stay whole).
    Returns a note of what was written."""
    made = []
    selected = selected_objects()
    active = bpy.context.view_layer.objects.active
    try:
        image = bpy.data.images.new("Thermal False Colour", values.shape[1], values.shape[0], alpha=False)
        made.append(image)
        # The PNG encoded here and packed as the image's file, which glTF's exporter then takes as
        # it is: float pixels handed to Blender are turned into bytes, encoded when packed and
        # again by the exporter (1.1 s at 2048^2, against 0.3 s this way)
        png = false_colour_png(values, vmin, vmax, scene_colormap())
        image.pack(data=png, data_len=len(png))
        image.source = "FILE"
        image.file_format = "PNG"
        mat = node_material("Thermal False Colour")
        made.append(mat)
        emit(mat, uv_texture(mat, image, uv_name).outputs["Color"])
        decimated = _decimated_copy(target, uv_name, max_triangles)
        mesh = target.data.copy() if decimated is None else decimated[0]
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
        # the selection back first: the view layer lists an object removed a moment ago until it is
        # updated, and reading that entry crashed Blender now and then
        select_only(selected, active=active)
        for idblock in made:
            collection = {bpy.types.Object: bpy.data.objects, bpy.types.Mesh: bpy.data.meshes,
                          bpy.types.Material: bpy.data.materials, bpy.types.Image: bpy.data.images}[type(idblock)]
            collection.remove(idblock)
    if decimated is None:
        return "mesh with the false-colour texture (values in temperature.exr)"
    return (f"mesh with the false-colour texture (values in temperature.exr), decimated for viewers from "
            f"{decimated[1]:,} to {max_triangles:,} triangles at most (vertex clustering, {decimated[2]:.3g} units)")
