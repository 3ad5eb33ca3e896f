"""The texels of a UV layout and their surface points, rasterised without Cycles.

A bake's setup needs, for every texel a UV chart covers, the world position, the normal and the
component id of the surface point it samples. Cycles gets them by baking the POSITION and NORMAL
passes and the component attribute (three renders of the whole texture). They are a rasterisation
of the UV layout with barycentric interpolation, which one compiled loop does here, the way
Blender's bake lays out its samples (RE_bake_pixels_populate): texel (x, y) samples the point
(x + 0.501, y + 0.502) of the texture in texels, the last triangle holding that point wins, and
the surface point has that point's barycentric coordinates in its triangle. Cycles stays the
reference (scene/bake.py bakes it where numba is missing; tests/test_texel_raster.py holds the
two to each other). Differences: positions and normals are float64 here, float32 there (a few
1e-7 of the coordinates), and Cycles' NORMAL pass carries a +1e-5 bias per channel from its
colour encoding that this has not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.compiled import KERNEL_LOCK, compiled_kernels


@dataclass
class TriangleMesh:
    """A mesh's loop triangles as the bake sees them, world frame."""

    uv: np.ndarray  # (m, 3, 2) UV of each corner, 0..1
    positions: np.ndarray  # (m, 3, 3) world position of each corner
    normals: np.ndarray  # (m, 3, 3) world shading normal of each corner (used where smooth)
    smooth: np.ndarray  # (m,) bool: the normal is interpolated (else the triangle's own)
    component: np.ndarray  # (m,) int32 component id (0: untagged)


def flat_normals(positions: np.ndarray) -> np.ndarray:
    """(m, 3) unit geometric normals of the triangles (corner order: counter-clockwise is front),
    what a renderer shades a flat triangle with; 0 for a degenerate one."""
    n = np.cross(positions[:, 1] - positions[:, 0], positions[:, 2] - positions[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def rasterise(mesh: TriangleMesh, resolution: int):
    """(covered flat texel indices in Blender row order, positions (n, 3), normals (n, 3), component
    ids (n,)) of the texture's texels, or None where the compiled loops are not available (the
    caller bakes them with Cycles then)."""
    kernels = compiled_kernels()
    if kernels is None:
        return None
    uv = np.ascontiguousarray(np.asarray(mesh.uv, np.float64) * resolution)
    tri_map = np.full(resolution * resolution, -1, np.int32)
    corners = np.ascontiguousarray(np.concatenate([mesh.positions, mesh.normals], axis=2), np.float64)
    flat = np.ascontiguousarray(flat_normals(np.asarray(mesh.positions, np.float64)))
    smooth = np.ascontiguousarray(mesh.smooth, np.bool_)
    with KERNEL_LOCK:
        kernels.rasterise_uv(uv, resolution, tri_map)
        covered = np.flatnonzero(tri_map >= 0)
        tri = tri_map[covered]
        positions = np.empty((len(covered), 3), np.float64)
        normals = np.empty((len(covered), 3), np.float64)
        kernels.interpolate_texels(covered, tri, uv, resolution, corners, flat, smooth, positions, normals)
    return covered, positions, normals, np.asarray(mesh.component, np.int32)[tri]
