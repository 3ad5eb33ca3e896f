"""Review: result images in Blender, a false-colour material, and a preview render.

The review material is applied by a Geometry Nodes modifier ("Thermal Review") that sets it on
every face of the evaluated mesh, so the user's own materials and slots stay untouched and
removing the modifier removes the review without loss.
"""

import bpy
import numpy as np

from ..io.colormaps import linear_to_srgb
from .false_colour import false_colour_ramp
from .materials import emit, node_material, uv_texture

REVIEW_MATERIAL = "Thermal Review"
REVIEW_MODIFIER = "Thermal Review"
REVIEW_GROUP = "Thermal Review Material"


def chart_image(name, bgr: np.ndarray):
    """A plot drawn with OpenCV (BGR uint8, top row first) as a Blender image, replaced in place."""
    h, w = bgr.shape[:2]
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = bgr[::-1, :, ::-1].astype(np.float32) / 255.0
    image = bpy.data.images.get(name) or bpy.data.images.new(name, w, h)
    image.use_fake_user = True  # shown in an Image Editor, used by nothing: kept in the .blend all the same
    if tuple(image.size) != (w, h):
        image.scale(w, h)
    image.pixels.foreach_set(rgba.ravel())
    return image


def float_image(name, blender_rows: np.ndarray, txn=None):
    """A float, Non-Color image holding one channel in R (NaN kept), packed as EXR in the .blend."""
    h, w = blender_rows.shape
    image = bpy.data.images.get(name)
    if image is not None and (image.size[0], image.size[1]) != (w, h):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, w, h, alpha=False, float_buffer=True, is_data=True)
        if txn is not None:
            txn.track(image)
    image.colorspace_settings.name = "Non-Color"
    image.file_format = "OPEN_EXR"
    rgba = np.zeros((h, w, 4), np.float32)
    rgba[..., 0] = rgba[..., 1] = rgba[..., 2] = blender_rows
    rgba[..., 3] = 1.0
    image.pixels.foreach_set(rgba.ravel())
    image.update()
    return image


def file_float_image(name, path):
    """A float, Non-Color image named `name` that reads the single-channel OpenEXR at `path`
    (io.outputs.write_exr's: Blender reads its one channel into R, G and B, NaN kept, A = 1, the
    float_image of the same array). The file need not be complete yet: the image reads it when
    its pixels are first wanted, and reload() (once it is) forgets an earlier failed read.
    An image of that name already there is replaced, its users given the new one."""
    image = bpy.data.images.new(name, 1, 1, alpha=False, float_buffer=True, is_data=True)
    old = bpy.data.images.get(name)
    if old is not None and old != image:  # new() named it "name.001": the old one gives way
        old.user_remap(image)
        bpy.data.images.remove(old)
        image.name = name
    image.source = "FILE"
    image.filepath = str(path)
    image.colorspace_settings.name = "Non-Color"
    image.file_format = "OPEN_EXR"
    return image


def review_material(image, vmin, vmax, uv_name):
    mat = node_material(REVIEW_MATERIAL, reuse=True)
    tex = uv_texture(mat, image, uv_name)
    remap, ramp = false_colour_ramp(mat.node_tree, tex.outputs["Color"], "Range")
    remap.inputs["From Min"].default_value = vmin
    remap.inputs["From Max"].default_value = vmax
    emit(mat, ramp.outputs["Color"])
    mat["thermal_range"] = (float(vmin), float(vmax))
    return mat


def _review_group(material):
    group = bpy.data.node_groups.get(REVIEW_GROUP)
    if group is None:
        group = bpy.data.node_groups.new(REVIEW_GROUP, "GeometryNodeTree")
        group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
        group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
        gin, gout = group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")
        setmat = group.nodes.new("GeometryNodeSetMaterial")
        setmat.name = "Set Material"
        group.links.new(gin.outputs["Geometry"], setmat.inputs["Geometry"])
        group.links.new(setmat.outputs["Geometry"], gout.inputs["Geometry"])
    group.nodes["Set Material"].inputs["Material"].default_value = material
    return group


def show_review(obj, image, vmin, vmax, uv_name):
    """Apply (or update) the false-colour review on obj without touching its materials."""
    material = review_material(image, vmin, vmax, uv_name)
    mod = obj.modifiers.get(REVIEW_MODIFIER) or obj.modifiers.new(REVIEW_MODIFIER, "NODES")
    mod.node_group = _review_group(material)
    return mod


def remove_review(obj):
    mod = obj.modifiers.get(REVIEW_MODIFIER)
    if mod is not None:
        obj.modifiers.remove(mod)


def render_preview(scene, obj, camera_obj, width=800, height=600, also=()) -> np.ndarray:
    """A Cycles render of the review (emission only: one sample per pixel is noise-free), linear RGB.
    Only `obj` (and the objects in `also`) render: the sparse points, the anomaly markers and
    whatever else the scene holds would cover the false colours the preview is there to show."""
    import os
    import tempfile

    saved = (scene.render.engine, scene.camera, scene.render.resolution_x, scene.render.resolution_y,
             scene.render.resolution_percentage, scene.cycles.samples, scene.render.filepath,
             scene.render.image_settings.file_format, scene.world, scene.render.pixel_aspect_x,
             scene.render.pixel_aspect_y, scene.render.image_settings.color_depth, scene.render.dither_intensity,
             scene.cycles.use_denoising)
    fd, path = tempfile.mkstemp(suffix=".exr")
    os.close(fd)
    hidden = {o.name: o.hide_render for o in scene.objects}
    shown = {obj.name, *(o.name for o in also)}
    had_result = "Render Result" in bpy.data.images
    # the add-on's emissive materials are not lights (materials.emit): a twin saved before they
    # said so renders its preview without Cycles' light tree over its triangles all the same
    sampled = {m.name: m.cycles.emission_sampling for m in bpy.data.materials
               if m.name.startswith("Thermal ") and getattr(m, "cycles", None) is not None}
    try:
        for name in sampled:
            bpy.data.materials[name].cycles.emission_sampling = "NONE"
        for o in scene.objects:  # the review is emission only: projectors would only cost time
            o.hide_render = o.name not in shown
        scene.render.engine = "CYCLES"
        scene.camera = camera_obj
        scene.render.resolution_x, scene.render.resolution_y = width, height
        scene.render.resolution_percentage = 100
        scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
        scene.cycles.samples = 4
        scene.world = None
        scene.render.image_settings.file_format = "OPEN_EXR"
        scene.render.image_settings.color_depth = "32"  # half floats would cost up to 2/255 in sRGB
        scene.render.dither_intensity = 0.0  # dither noise would blur the false colours by 1-2/255
        scene.cycles.use_denoising = False  # the denoiser shifts flat emission colours by up to 2/255
        scene.render.filepath = path
        bpy.ops.render.render(write_still=True)
        import cv2

        img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        return linear_to_srgb(img[..., 2::-1][..., :3])  # the Standard view transform, exactly
    finally:
        (scene.render.engine, scene.camera, scene.render.resolution_x, scene.render.resolution_y,
         scene.render.resolution_percentage, scene.cycles.samples, scene.render.filepath,
         scene.render.image_settings.file_format, scene.world, scene.render.pixel_aspect_x,
         scene.render.pixel_aspect_y, scene.render.image_settings.color_depth, scene.render.dither_intensity,
         scene.cycles.use_denoising) = saved
        for name, was in hidden.items():
            if name in scene.objects:
                scene.objects[name].hide_render = was
        for name, was in sampled.items():
            bpy.data.materials[name].cycles.emission_sampling = was
        if not had_result and "Render Result" in bpy.data.images:
            bpy.data.images.remove(bpy.data.images["Render Result"])
        os.remove(path)


def preview_image(target, centres, vmin, vmax, unit):
    """A false-colour render of the target from the mean viewing direction, with a legend."""
    from ..io.outputs import add_legend
    from .false_colour import scene_colormap

    scene = bpy.context.scene
    cam_data = bpy.data.cameras.new("Thermal Preview")
    cam = bpy.data.objects.new("Thermal Preview", cam_data)
    scene.collection.objects.link(cam)
    try:
        _frame_camera(cam, target, centres)
        image = render_preview(scene, target, cam)
    finally:
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
    return add_legend(image, vmin, vmax, unit, scene_colormap())


def _frame_camera(cam, target, centres):
    """Look at the target's bounding box from the mean thermal viewing direction."""
    from mathutils import Matrix, Vector

    from ..base.conventions import Rigid3, blender_matrix_world

    centres = np.asarray(centres, np.float64).reshape(-1, 3)
    corners = np.array([target.matrix_world @ Vector(c) for c in target.bound_box])
    middle = corners.mean(axis=0)
    radius = float(np.linalg.norm(corners - middle, axis=1).max())
    direction = centres.mean(axis=0) - middle
    direction /= max(np.linalg.norm(direction), 1e-9)
    cam.data.lens = 35.0
    eye = middle + direction * radius * 2.2
    z = middle - eye
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.95 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rot = np.stack([x, y, z])
    cam.matrix_world = Matrix(blender_matrix_world(Rigid3(rot, -rot @ eye)).tolist())
    cam.data.clip_end = radius * 10
