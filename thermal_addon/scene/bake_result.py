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


def temperature_image():
    """The temperature texture of the scene: degrees C when the radiometric line was applied, else
    what the bake wrote (None before any bake)."""
    return bpy.data.images.get(CELSIUS_IMAGE) or bpy.data.images.get(BAKED_IMAGE)


def image_units(image) -> str:
    return image.get(UNITS_PROPERTY, "C" if image.name == CELSIUS_IMAGE else "raw")


def show_result(target, result, value_texture, counts, uv_name, units: str | None = None):
    """Result images in Blender and the false-colour review on the target; returns the range."""
    vmin, vmax = display_range(value_texture)
    image = review.float_image(BAKED_IMAGE, value_texture)
    views = review.float_image(VIEWS_IMAGE, result.texture(counts.astype(np.float32), fill=0.0))
    image.use_fake_user = views.use_fake_user = True  # results: kept in the .blend even when nothing shows them
    if units is not None:
        image[UNITS_PROPERTY] = units
    review.show_review(target, image, vmin, vmax, uv_name)
    return vmin, vmax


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
