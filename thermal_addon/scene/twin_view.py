"""Make a baked scene ready to look at when the .blend is opened (the batch run's hand-off to
reviewers): the sparse points out of renders, a camera framing the twin as the scene camera, a
legend in that camera's view (an image plane parented to it, so renders include it), Cycles with
the Standard view transform (the projectors are Cycles lights; Standard shows the colour map's
own colours)."""

import contextlib

import bpy
import numpy as np

from ..io.outputs import add_legend
from .collections import kind_collection
from .false_colour import scene_colormap
from .materials import emit, node_material

VIEW_CAMERA = "Thermal Twin View"
LEGEND = "Thermal Legend"


def legend_image(vmin: float, vmax: float, unit: str, cmap: str, height: int = 512) -> np.ndarray:
    """The legend of preview.png (outputs.add_legend) on its own: sRGB float (h, w, 3), top row first."""
    bgr = add_legend(np.ones((height, 1, 3)), vmin, vmax, unit, cmap)
    return bgr[:, 1:, ::-1].astype(np.float64) / 255.0


@contextlib.contextmanager
def review_ready(scene, target, centres, vmin: float, vmax: float, unit: str):
    """The scene made ready for review during the block (to save a copy of it), then put back:
    the settings, the camera, and the objects, images and materials made for it."""
    from .transaction import new_ids_since, remove_ids, snapshot_ids

    render, view = scene.render, scene.view_settings
    saved = (scene.camera, render.engine, scene.cycles.samples, view.view_transform, view.look,
             render.resolution_x, render.resolution_y, render.resolution_percentage,
             {o.name: o.hide_render for o in scene.objects})
    before = snapshot_ids()
    try:
        yield prepare_for_review(scene, target, centres, vmin, vmax, unit)
    finally:
        remove_ids(new_ids_since(before))
        (scene.camera, render.engine, scene.cycles.samples, view.view_transform, view.look,
         render.resolution_x, render.resolution_y, render.resolution_percentage, hidden) = saved
        for name, value in hidden.items():
            if name in scene.objects:
                scene.objects[name].hide_render = value


def make_review_ready(scene, target):
    """The GUI's review-ready step (Make Review Ready, and the end of a bake from the panel): what
    the CLI's thermal_twin.blend gets (prepare_for_review), kept, for the twin shown on `target`:
    its review range, its texture's units, framed from where the projectors look. Returns the camera."""
    from ..base.errors import InputError
    from .bake_result import image_units, temperature_image
    from .projectors import projectors
    from .review import REVIEW_MATERIAL, REVIEW_MODIFIER

    mat = bpy.data.materials.get(REVIEW_MATERIAL)
    image = temperature_image()
    if REVIEW_MODIFIER not in target.modifiers or mat is None or image is None:
        raise InputError(f"{target.name!r} shows no baked twin: bake it first (Bake panel)")
    nodes = mat.node_tree.nodes if mat.node_tree else {}
    if "Range" in nodes:  # the Review panel's Min and Max edit this node
        vmin, vmax = (nodes["Range"].inputs[k].default_value for k in ("From Min", "From Max"))
    else:
        vmin, vmax = mat.get("thermal_range", (scene.thermal.display_min, scene.thermal.display_max))
    lights = projectors(scene)
    centres = [np.array(o.matrix_world.translation) for o in lights] or [np.array(target.location) + (0, -10, 5)]
    return prepare_for_review(scene, target, centres, float(vmin), float(vmax), image_units(image))


def prepare_for_review(scene, target, centres, vmin: float, vmax: float, unit: str):
    """Scene camera framing the twin, the legend in its view, Cycles for the projectors."""
    from .review import _frame_camera

    cam = bpy.data.objects.get(VIEW_CAMERA)
    if cam is None:
        cam = bpy.data.objects.new(VIEW_CAMERA, bpy.data.cameras.new(VIEW_CAMERA))
        kind_collection("Review").objects.link(cam)
    _frame_camera(cam, target, centres)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 1600, 1000, 100
    _place_legend(cam, scene, legend_image(vmin, vmax, unit, scene_colormap()))
    for coll in bpy.data.collections:
        if coll.get("thermal_kind") == "Points":
            for obj in coll.all_objects:
                obj.hide_render = True  # the sparse points stay in the viewport, out of the renders
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 16
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    return cam


def _place_legend(cam, scene, rgb: np.ndarray):
    """A plane just beyond the camera's near clip, in the right-hand fifth of its view."""
    h, w = rgb.shape[:2]
    image = bpy.data.images.get(LEGEND) or bpy.data.images.new(LEGEND, w, h, alpha=False)
    image.scale(w, h)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = rgb[::-1]  # Blender rows run bottom-up
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    mat = node_material(LEGEND, reuse=True)
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    emit(mat, tex.outputs["Color"])
    obj = bpy.data.objects.get(LEGEND)
    if obj is None:
        mesh = bpy.data.meshes.new(LEGEND)
        mesh.from_pydata([(-0.5, -0.5, 0), (0.5, -0.5, 0), (0.5, 0.5, 0), (-0.5, 0.5, 0)], [], [(0, 1, 2, 3)])
        uv = mesh.uv_layers.new(name="UVMap")
        uv.data.foreach_set("uv", [0, 0, 1, 0, 1, 1, 0, 1])
        mesh.materials.append(mat)
        obj = bpy.data.objects.new(LEGEND, mesh)
        kind_collection("Review").objects.link(obj)
    obj.parent = cam
    obj.matrix_parent_inverse.identity()
    data = cam.data
    depth = data.clip_start * 2.0
    aspect = scene.render.resolution_y / scene.render.resolution_x
    half_w = depth * data.sensor_width / 2 / data.lens  # sensor fit AUTO on a landscape frame
    half_h = half_w * aspect
    height = 1.6 * half_h
    width = height * w / h
    obj.location = (half_w - width / 2 - 0.03 * half_w, 0.0, -depth)
    obj.scale = (width, height, 1.0)
    obj.hide_select = True
    return obj
