"""The multi-view profile of a surface point, from the projectors in the scene."""

from __future__ import annotations

import json

import bpy
import numpy as np
from mathutils import Vector

from ..base.errors import InputError
from ..inspection.profile import point_profile, profile_chart
from .projectors import image_pixels, views_from_projectors
from .review import chart_image

CHART_IMAGE = "Thermal Point Profile"


def _projector_images(lookup):
    def images(view):
        image = lookup[view.name].data.thermal.image
        w, h = image.size
        px = image_pixels(image).reshape(h, w, 4)[::-1]  # Blender rows are bottom-up
        weight = px[..., 1].astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            values = np.where(weight > 0, px[..., 0] / weight, np.nan)
        return values, weight, px[..., 2] > 0.5

    return images


def _occluded_by(scene):
    depsgraph = bpy.context.evaluated_depsgraph_get()

    def occluded(centre, point):
        d = np.asarray(point) - np.asarray(centre)
        dist = float(np.linalg.norm(d))
        hit, *_ = scene.ray_cast(depsgraph, Vector(centre), Vector(d / dist), distance=dist * (1 - 1e-4) - 1e-3)
        return bool(hit)

    return occluded


def surface_normal(target, point):
    """World normal of the target's surface nearest to a world point."""
    inv = target.matrix_world.inverted()
    ok, _, normal, _ = target.closest_point_on_mesh(inv @ Vector(point))
    if not ok:
        raise InputError(f"no surface of {target.name!r} near {tuple(point)}")
    return np.array((target.matrix_world.to_3x3().inverted().transposed() @ normal).normalized())


def profile_at(scene, target, point, unit="C"):
    """Profile entries at a world point of target; also the chart image and the scene's JSON copy."""
    pairs = views_from_projectors(scene)
    if not pairs:
        raise InputError("there are no thermal projectors (Add Thermal Projectors first)")
    lookup = {view.name: obj for view, obj in pairs}
    entries = point_profile(point, surface_normal(target, point), [v for v, _ in pairs], _projector_images(lookup),
                            _occluded_by(scene), scene.thermal.max_incidence_deg)
    chart_image(CHART_IMAGE, profile_chart(entries, unit=unit))
    scene.thermal["profile_json"] = json.dumps([vars(e) for e in entries])
    return entries

