"""Statistics and anomalies of the texture baked earlier in this scene (the Components panel)."""

from __future__ import annotations

import json

import bpy

from ..base.errors import InputError
from ..geo.georeference import scale_of
from ..inspection.summary import inspect
from .anomaly_markers import show_anomalies
from .bake_result import BAKED_IMAGE, VIEWS_IMAGE, image_units, temperature_image
from .components import records
from .mesh_arrays import component_areas
from .surface_sampling import image_values


def summary(statistics: dict) -> dict:
    """What the panel keeps on the scene: the statistics without the histograms."""
    return {name: {k: v for k, v in st.items() if k != "histogram"} for name, st in statistics.items()}


def inspect_texels(scene, target, resolution, covered, positions, component, values, counts, units,
                   length_scale: float | None = None):
    """Emissivity, statistics and anomalies with the scene's component table and settings; the
    anomalies go to the scene (list and markers). length_scale: metres per scene unit (default:
    the scale of the scene's georeference, else 1: a survey not georeferenced is taken as metric)."""
    found = inspect(resolution, covered, positions, component, values, counts, units=units,
                    **inspection_settings(scene, target, length_scale))
    show_anomalies(scene, found.anomalies, units)
    return found


def inspection_settings(scene, target, length_scale: float | None = None) -> dict:
    """inspect()'s keywords that come from the scene: the component table and the inspection
    settings, the components' areas on the mesh, the length scale (default: the georeference's)."""
    settings = scene.thermal
    return {"components": records(scene), "boundary_margin_m": settings.boundary_margin,
            "min_anomaly_area_m2": settings.min_anomaly_area, "surface_m2": component_areas(target),
            "extremes_min_views": settings.extremes_min_views,
            "length_scale": georeference_scale(scene) if length_scale is None else length_scale}


def georeference_scale(scene) -> float:
    """Metres per reconstruction unit: the scale of the scene's georeference, else 1."""
    return scale_of(json.loads(scene.thermal.georeference_json) if scene.thermal.georeference_json else None)


def inspect_scene(scene, target):
    """Bake the target's texel geometry, then statistics and anomalies of the temperature texture.

    Returns (Inspection, TexelGeometry, the temperature image used, its units)."""
    image = temperature_image()
    counts_image = bpy.data.images.get(VIEWS_IMAGE)
    if image is None or counts_image is None:
        missing = BAKED_IMAGE if image is None else VIEWS_IMAGE
        raise InputError(f"bake a thermal texture first (there is no {missing!r} image)")
    res = image.size[0]
    if image.size[0] != image.size[1] or tuple(counts_image.size) != tuple(image.size):
        raise InputError(f"the images {image.name!r} and {counts_image.name!r} are not one square bake")
    from .bake import bake_texel_geometry

    geometry = bake_texel_geometry(scene, target, res, scene.thermal.device)
    values = image_values(image).reshape(-1)[geometry.covered]
    counts = image_values(counts_image).reshape(-1)[geometry.covered]
    units = image_units(image)
    found = inspect_texels(scene, target, res, geometry.covered, geometry.positions, geometry.component, values,
                           counts, units)
    scene.thermal.statistics_json = json.dumps(summary(found.statistics))
    scene.thermal.statistics_units = units
    return found, geometry, image, units
