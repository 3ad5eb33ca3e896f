"""Spatial chunks of a bake target, so each view bakes only what its frustum can contain.

A facade image sees a few per cent of a large model; Cycles' bake cost is per texel of the
selected objects, so the target is split (temporary copies, same UVs, same geometry) into a grid
of chunks by face centre, and each view bakes the chunks whose bounding box can project into its
image. Chunks not baked read as "not seen", which is exact: their texels lie outside the frame.
"""

from __future__ import annotations

import bmesh
import bpy
import numpy as np

AUTO_FACES_PER_CHUNK = 2000
MAX_CHUNKS = 64


def chunk_count(n_faces: int, setting: int) -> int:
    """Number of chunks: the survey's [bake] chunks, or automatic (0): one per 2,000 faces, <= 64."""
    if setting > 0:
        return setting
    return int(min(MAX_CHUNKS, n_faces // AUTO_FACES_PER_CHUNK))


def make_chunks(target, count: int, material, txn_created: list):
    """Split target's faces on a grid into <= count chunk objects; returns [(obj, world corners)]."""
    mesh = target.data
    n = len(mesh.polygons)
    centres = np.empty(n * 3, np.float64)
    mesh.polygons.foreach_get("center", centres)
    centres = centres.reshape(-1, 3)
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    extent = np.maximum(hi - lo, 1e-9)
    # cubic cells, as small as keeps their number at most `count` (flat models get flat grids)
    dims, k = np.ones(3), 1
    while True:
        candidate = np.maximum(1, np.ceil(extent / (extent.max() / (k + 1)) - 1e-9))
        if np.prod(candidate) > count:
            break
        dims, k = candidate, k + 1
    cell = np.minimum(((centres - lo) / extent * dims).astype(int), dims.astype(int) - 1)
    flat = np.ravel_multi_index(cell.T, dims.astype(int))
    matrix = np.array(target.matrix_world, np.float64)
    chunks = []
    collection = bpy.context.scene.collection
    for c in np.unique(flat):
        bm = bmesh.new()
        bm.from_mesh(mesh)
        bm.faces.ensure_lookup_table()
        drop = [f for f, keep in zip(bm.faces, flat == c) if not keep]
        bmesh.ops.delete(bm, geom=drop, context="FACES")
        data = bpy.data.meshes.new(f"Thermal Chunk {c}")
        txn_created.append(data)
        bm.to_mesh(data)
        bm.free()
        data.materials.append(material)
        obj = bpy.data.objects.new(data.name, data)
        txn_created.append(obj)
        obj.matrix_world = target.matrix_world
        collection.objects.link(obj)
        co = np.empty(len(data.vertices) * 3, np.float64)
        data.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
        mn, mx = co.min(axis=0), co.max(axis=0)
        corners = np.array([[x, y, z] for x in (mn[0], mx[0]) for y in (mn[1], mx[1]) for z in (mn[2], mx[2])])
        chunks.append((obj, corners))
    return chunks


def image_extent(camera, margin_px: float = 2.0):
    """Bounds (u0, u1, v0, v1) of the image in normalized coordinates (x/z, y/z), from its border."""
    w, h = camera.width, camera.height
    t = np.linspace(0, 1, 65)
    border = np.concatenate([np.column_stack([t * w, np.zeros_like(t)]), np.column_stack([t * w, np.full_like(t, h)]),
                             np.column_stack([np.zeros_like(t), t * h]), np.column_stack([np.full_like(t, w), t * h])])
    border = border + np.sign(border - [w / 2, h / 2]) * margin_px
    uv = camera.cam_from_img(border)
    if not np.all(np.isfinite(uv)):
        return None  # a model that cannot unproject its whole border (very wide fisheye): no culling
    return uv[:, 0].min(), uv[:, 0].max(), uv[:, 1].min(), uv[:, 1].max()


def chunk_in_view(corners, view, extent) -> bool:
    """Conservative: False only when the chunk's bounding box cannot project into the image."""
    if extent is None:
        return True
    p = view.thermal_from_world.apply(corners)
    z = p[:, 2]
    if np.all(z <= 1e-9):
        return False
    if np.any(z <= 1e-9):
        return True  # straddles the camera plane: keep it
    u, v = p[:, 0] / z, p[:, 1] / z
    u0, u1, v0, v1 = extent
    return not (u.max() < u0 or u.min() > u1 or v.max() < v0 or v.min() > v1)
