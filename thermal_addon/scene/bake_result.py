"""The images a bake leaves in the scene, and showing them on the target.

BAKED_IMAGE holds the fused bake in the units its "thermal_units" property names: degrees C when
the bake was calibrated (the survey bake with probes, a known line or values in C), raw sensor
units when it was not (the GUI bake). CELSIUS_IMAGE is the GUI calibration's degrees C beside it.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..io.outputs import display_range
from . import review

BAKED_IMAGE = "Thermal Temperature"
CELSIUS_IMAGE = "Thermal Temperature C"
VIEWS_IMAGE = "Thermal Views"
UNITS_PROPERTY = "thermal_units"
# BAKED_IMAGE's values from its projectors' values: [slope, intercept] (the bake's radiometric
# line; [1, 0] when it applied none), and whether an emissivity correction followed (per component)
LINE_PROPERTY = "thermal_line"
EMISSIVITY_PROPERTY = "thermal_emissivity_applied"


def temperature_image():
    """The temperature texture of the scene: degrees C when the radiometric line was applied, else
    what the bake wrote (None before any bake)."""
    return bpy.data.images.get(CELSIUS_IMAGE) or bpy.data.images.get(BAKED_IMAGE)


def image_units(image) -> str:
    return image.get(UNITS_PROPERTY, "C" if image.name == CELSIUS_IMAGE else "raw")


def show_result(target, result, value_texture, counts, uv_name, units: str | None = None, line=(1.0, 0.0),
                emissivity_applied: bool = False, files=None):
    """Result images in Blender and the false-colour review on the target; returns the range.
    line: (slope, intercept) from the projectors' values to the texture's, before an emissivity
    correction (emissivity_applied), both kept on the image (view_line). files: (the value
    texture's OpenEXR, the view counts'), io.outputs.write_exr's of the same arrays: the images
    read them (review.file_float_image) instead of holding pixels of their own."""
    vmin, vmax = display_range(value_texture)
    if files is not None:
        image, views = review.file_float_image(BAKED_IMAGE, files[0]), review.file_float_image(VIEWS_IMAGE, files[1])
    else:
        image = review.float_image(BAKED_IMAGE, value_texture)
        views = review.float_image(VIEWS_IMAGE, result.texture(counts.astype(np.float32), fill=0.0))
    image.use_fake_user = views.use_fake_user = True  # results: kept in the .blend even when nothing shows them
    if units is not None:
        image[UNITS_PROPERTY] = units
    image[LINE_PROPERTY] = [float(line[0]), float(line[1])]
    image[EMISSIVITY_PROPERTY] = bool(emissivity_applied)
    review.show_review(target, image, vmin, vmax, uv_name)
    return vmin, vmax


def view_line(scene, image):
    """How a projector's values become the values of `image` (temperature_image()): ((slope,
    intercept), emissivity applied), or (None, why not) when the scene does not hold the line.
    The GUI calibration's CELSIUS_IMAGE is its fit applied to BAKED_IMAGE."""
    base = bpy.data.images.get(BAKED_IMAGE) if image.name == CELSIUS_IMAGE else image
    if base is None:
        return None, "the raw bake the calibrated texture was made from is gone"
    if LINE_PROPERTY not in base:  # a bake from before the scene kept the line and each view's shading
        return None, "the twin was baked before the scene kept each view's line and shading: bake it again"
    slope, intercept = (float(c) for c in base[LINE_PROPERTY])
    if image.name == CELSIUS_IMAGE:
        if not scene.thermal.has_fit:
            return None, "the calibrated texture's fit is gone from the scene (Calibration panel: fit again)"
        a, b = scene.thermal.slope, scene.thermal.intercept
        slope, intercept = a * slope, a * intercept + b
    return (slope, intercept), bool(base.get(EMISSIVITY_PROPERTY, False))


def apply_result(scene, target, result, mode: str, min_views: int = 1, units: str | None = None) -> str:
    """The bake operator's ending: fused values as images and the review material; a one-line summary.
    A twin no texel of which has min_views views is refused (EmptyTwin) before anything changes.
    units: what the values are ("C" for a survey in degrees C, "raw"), kept on the image."""
    from ..bake.checks import check_seen

    fused = result.fusion.result(mode, min_views)
    check_seen(fused.value, min_views, key="Bake panel: Min Views")
    texture = result.texture(fused.value)
    uv_name = target.data.uv_layers.active.name
    vmin, vmax = show_result(target, result, texture, fused.count, uv_name, units)
    settings = scene.thermal
    settings.display_min, settings.display_max = vmin, vmax
    seen = float(np.isfinite(fused.value).mean()) if len(fused.value) else 0.0
    return (f"Baked {len(result.views)} views ({mode}) into {BAKED_IMAGE}: {seen:.0%} of texels seen, "
            f"{result.timings['total_s']:.1f} s")
