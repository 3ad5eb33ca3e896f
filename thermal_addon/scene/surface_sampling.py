"""Values of a baked texture at surface points, averaged over a small disk on the surface.

A probe touches a few square centimetres, not one texel: points on a grid within `radius` in the
surface's tangent plane are snapped to the mesh (closest_point_on_mesh), their UVs interpolated
from the face's corners, and the texels there averaged (NaN texels, which no view saw, skipped).
"""

import numpy as np
from mathutils import Vector
from mathutils.interpolate import poly_3d_calc


def uv_at(obj, point_local, face_index, uv_layer):
    mesh = obj.data
    poly = mesh.polygons[face_index]
    corners = [mesh.vertices[i].co for i in poly.vertices]
    weights = poly_3d_calc(corners, point_local)
    uv = Vector((0.0, 0.0))
    for w, loop in zip(weights, poly.loop_indices):
        uv += w * uv_layer.data[loop].uv
    return uv


def image_values(image) -> np.ndarray:
    """The image's first channel as (height, width), Blender row order."""
    w, h = image.size
    buf = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(buf)
    return buf.reshape(h, w, 4)[..., 0]


def sample_disk(obj, values: np.ndarray, point_world, radius=0.03, steps=5):
    """Mean texel value over a disk of `radius` metres around a world point; (mean, texels used)."""
    inv = obj.matrix_world.inverted()
    local = inv @ Vector(point_world)
    found, centre, normal, face = obj.closest_point_on_mesh(local)
    if not found:
        return float("nan"), 0
    normal = normal.normalized()
    tangent = normal.orthogonal().normalized()
    bitangent = normal.cross(tangent)
    scale = (inv.to_3x3() @ Vector((radius, 0.0, 0.0))).length  # radius in object units
    uv_layer = obj.data.uv_layers.active
    h, w = values.shape
    seen = {}
    for a in np.linspace(-1, 1, steps):
        for b in np.linspace(-1, 1, steps):
            if a * a + b * b > 1.0:
                continue
            p = centre + (tangent * a + bitangent * b) * scale
            ok, q, _, f = obj.closest_point_on_mesh(p)
            if not ok:
                continue
            uv = uv_at(obj, q, f, uv_layer)
            col, row = int(uv.x * w), int(uv.y * h)
            if 0 <= col < w and 0 <= row < h:
                seen[(row, col)] = values[row, col]
    finite = [v for v in seen.values() if np.isfinite(v)]
    return (float(np.mean(finite)) if finite else float("nan")), len(finite)
