"""Independent references for bake tests and benches: the sample generators' own geometry and trimesh rays.

Nothing here calls the baker: texel centres come from the generators' charts (kit.texel_positions),
visibility from trimesh/embree ray casts, projection from thermal_addon's camera models.
"""

from __future__ import annotations

import numpy as np

from sample_scenes import kit


def texel_truth(module, resolution):
    """Texel centres, components, analytic temperature and interior mask of a generated scene."""
    charts = module.charts()
    kit.pack_atlas(charts, 8 if module.__name__.endswith("facade.generate") else 4, module.TEXTURE)
    chart, s, t, points = kit.texel_positions(charts, resolution)
    names = np.array([c.component for c in charts])
    on = chart >= 0
    component = np.where(on, names[np.maximum(chart, 0)], "")
    truth = np.full(chart.shape, np.nan)
    truth[on] = module.temperature(points[on], component[on])
    normals = np.full(points.shape, np.nan)
    for i, c in enumerate(charts):
        normals[chart == i] = c.normal
    interior = kit.interior_mask(charts, chart, s, t, getattr(module, "INTERIOR_MARGIN_M", 0.03))
    return {"charts": charts, "on": on, "points": points, "normals": normals, "component": component,
            "truth": truth, "interior": interior, "renderer": kit.Renderer(charts, module.temperature, -20.0)}


def reference_view(ref, view, max_incidence_deg):
    """Per texel (flat, Blender row order): seen by this view, and the COLMAP pixel of its centre."""
    on = ref["on"].ravel()
    pts = ref["points"].reshape(-1, 3)[on]
    nrm = ref["normals"].reshape(-1, 3)[on]
    centre = view.thermal_from_world.centre
    px = view.camera.img_from_cam(view.thermal_from_world.apply(pts))
    w, h = view.camera.width, view.camera.height
    in_frame = np.all(np.isfinite(px), axis=1) & (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    to_cam = centre - pts
    cos = np.einsum("ij,ij->i", to_cam, nrm) / np.linalg.norm(to_cam, axis=1)
    facing = cos > np.cos(np.radians(max_incidence_deg))
    # start the visibility ray a hair off the surface so the point's own face does not count
    lifted = pts + nrm * 1e-4
    visible = ref["renderer"].visible(lifted, centre, tolerance=2e-4)
    seen = np.zeros(on.size, bool)
    seen[on] = in_frame & facing & visible
    pixels = np.full((on.size, 2), np.nan)
    pixels[on] = px
    return seen, pixels


def near_edge(mask_2d: np.ndarray, on_2d: np.ndarray) -> np.ndarray:
    """Texels within one texel (8-neighbourhood) of a change of `mask` or of the chart border."""
    padded = np.pad(mask_2d, 1, mode="edge")
    padded_on = np.pad(on_2d, 1, constant_values=False)
    out = np.zeros(mask_2d.shape, bool)
    h, w = mask_2d.shape
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            nb = padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
            nb_on = padded_on[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
            out |= (nb != mask_2d) | ~nb_on
    return out
