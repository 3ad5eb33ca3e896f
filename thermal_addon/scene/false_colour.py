"""The false colour of the review material and the projectors' review path: the colour map's own
256-entry table as a 256x1 image ("Thermal Colormap"), sampled at the nearest texel, so a value
gets exactly the bin that colormaps.false_colour (the legend, preview.png, the GLB) gives it.
Changing the scene's colour map rewrites that one image: every review updates with it."""

import bpy
import numpy as np

from ..io.colormaps import DEFAULT, SIZE, srgb_to_linear, table

LUT_IMAGE = "Thermal Colormap"


def scene_colormap() -> str:
    settings = getattr(bpy.context.scene, "thermal", None)
    return getattr(settings, "colormap", DEFAULT) or DEFAULT


def colormap_image(name: str | None = None):
    """The table image, made or refilled with `name` (default: the scene's choice, else inferno).
    Its pixels are the table's sRGB values decoded to scene-linear, as shaders expect; with
    Blender's Standard view transform a render shows the table's sRGB values again."""
    name = name or scene_colormap()
    image = bpy.data.images.get(LUT_IMAGE)
    if image is None or tuple(image.size) != (SIZE, 1):
        if image is not None:
            bpy.data.images.remove(image)
        image = bpy.data.images.new(LUT_IMAGE, SIZE, 1, alpha=False, float_buffer=True, is_data=True)
        image.colorspace_settings.name = "Non-Color"
        image.use_fake_user = True
    rgba = np.ones((SIZE, 4), np.float32)
    rgba[:, :3] = srgb_to_linear(table(name))
    image.pixels.foreach_set(rgba.ravel())
    image.update()
    image["thermal_colormap"] = name
    return image


def false_colour_ramp(tree, value_socket, name: str):
    """Map Range (named `name`, 0..1 by default, clamped) -> (t, 0.5) -> the table image, nearest
    texel (floor(t * 256), the last texel for t = 1). Returns (map range node, image node)."""
    nodes, links = tree.nodes, tree.links
    remap = nodes.new("ShaderNodeMapRange")
    remap.name = remap.label = name
    remap.clamp = True
    links.new(value_socket, remap.inputs["Value"])
    uv = nodes.new("ShaderNodeCombineXYZ")
    uv.inputs["Y"].default_value = 0.5
    links.new(remap.outputs["Result"], uv.inputs["X"])
    lut = nodes.new("ShaderNodeTexImage")
    lut.image = colormap_image()
    lut.interpolation = "Closest"
    lut.extension = "EXTEND"
    links.new(uv.outputs["Vector"], lut.inputs["Vector"])
    return remap, lut


def set_colormap(scene):
    """The scene's colour map property changed: refill the table image (every review uses it)."""
    colormap_image(scene.thermal.colormap)
