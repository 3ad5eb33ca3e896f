"""A 2.5D terrain mesh from sparse COLMAP points, for nadir surveys without a mesh.

The points are expressed in their best-fit plane (PCA), triangulated in 2D (Delaunay, OpenCV's
Subdiv2D), and triangles with an edge far longer than the typical one (holes, the convex hull's
slivers) are dropped. UVs are the plane coordinates turned to the footprint's principal axes (its
minimum-area rectangle) and stretched to fill the square: a flight's footprint is a strip,
often diagonal in the plane, and scaled as one it filled 7 to 30 % of the texture (issue #34).
The texel is then a rectangle of the same size everywhere on the ground, longer along the
footprint's long side by its aspect ratio. A strip more than 2.25 times longer than wide is cut
across into k = round(sqrt(aspect)) bands stacked in the texture, so the texel's sides differ by
at most a factor 1.8 instead of the aspect ratio (a 4:1 strip: 1.0 instead of 4, and the same
ground detail from a texture a quarter the size). Its UVs are then per face corner: the
vertices on a cut keep one position and take a UV in each band.
"""

from __future__ import annotations

import numpy as np

from ..base.errors import InputError


def reliable_points(xyz, error, track_lengths, max_error_px=2.0, min_track=3):
    keep = (np.asarray(error) <= max_error_px) & (np.asarray(track_lengths) >= min_track)
    return np.asarray(xyz)[keep]


def plane_frame(points: np.ndarray, viewer=None):
    """Centre and axes (rows: u, v, normal) of the best-fit plane; the normal points towards
    `viewer` (the cameras: COLMAP's world has no up), or to +z without one."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    axes = vt.copy()
    # SVD's rows may form a left-handed frame; the faces are wound counter-clockwise in (u, v),
    # which faces u x v: make that the normal, or half of all terrains face away from the cameras
    axes[2] = np.cross(axes[0], axes[1])
    towards = (np.asarray(viewer, np.float64) - centre) if viewer is not None else np.array([0.0, 0.0, 1.0])
    if axes[2] @ towards < 0:
        axes[2] *= -1
        axes[1] *= -1
    return centre, axes


def delaunay(uv: np.ndarray) -> np.ndarray:
    import cv2

    # Subdiv2D works in float32 on an integer rectangle: scale to about 1e5 units, and key the
    # vertices by their exact float32 coordinates, which it hands back unchanged
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    scale = 1e5 / max(float(np.max(hi - lo)), 1e-12)
    pts = ((uv - lo) * scale + 10.0).astype(np.float32)
    extent = pts.max(axis=0)
    subdiv = cv2.Subdiv2D((0, 0, int(extent[0]) + 20, int(extent[1]) + 20))
    index = {}
    for i, (x, y) in enumerate(pts):
        if (float(x), float(y)) not in index:
            index[(float(x), float(y))] = i
            subdiv.insert((float(x), float(y)))
    faces = []
    for x1, y1, x2, y2, x3, y3 in subdiv.getTriangleList():
        tri = [index.get((float(x1), float(y1))), index.get((float(x2), float(y2))), index.get((float(x3), float(y3)))]
        if None not in tri:
            faces.append(tri)
    return np.array(faces, dtype=np.int64).reshape(-1, 3)


def terrain_mesh(points: np.ndarray, max_edge_factor: float = 4.0, viewer=None):
    """(vertices (N, 3), faces (M, 3), face-corner uv (M, 3, 2)) of a terrain through the points,
    facing `viewer`."""
    points = np.unique(np.asarray(points, np.float64), axis=0)
    if len(points) < 3:
        raise InputError(f"a terrain needs at least 3 reliable points, got {len(points)}")
    centre, axes = plane_frame(points, viewer)
    local = (points - centre) @ axes.T
    faces = delaunay(local[:, :2])
    if not len(faces):
        raise InputError("the points are degenerate (collinear): no terrain")
    edges = np.linalg.norm(local[faces][:, [1, 2, 0], :2] - local[faces][:, :, :2], axis=2)
    faces = faces[edges.max(axis=1) <= max_edge_factor * np.median(edges)]
    # counter-clockwise seen from above (+normal)
    a, b, c = (local[faces[:, k], :2] for k in range(3))
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    faces[cross < 0] = faces[cross < 0][:, [0, 2, 1]]
    return points, faces, footprint_uv(local[:, :2], faces)


BAND_GUTTER = 1.0 / 512  # UV space kept empty around each band: 2 texels at 1024^2, so no lookup mixes bands


def footprint_uv(plane: np.ndarray, faces: np.ndarray, bands: int | None = None) -> np.ndarray:
    """Face-corner UVs (M, 3, 2) in [0, 1] of points given in their plane (N, 2): turned so that
    the minimum-area rectangle of the faces' vertices is axis-aligned, each side then scaled to 1;
    a strip cut into bands along its long side, stacked along v (the module's docstring).
    Both keep the faces' winding. bands: how many (None: round(sqrt(aspect)))."""
    import cv2

    used = plane[np.unique(faces)] if len(faces) else plane
    centre = used.mean(axis=0)
    (_, _), (_, _), angle = cv2.minAreaRect((used - centre).astype(np.float32))
    a = np.deg2rad(angle)
    turned = (plane - centre) @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    ids = np.unique(faces)
    lo, hi = turned[ids].min(axis=0), turned[ids].max(axis=0)
    extent = np.maximum(hi - lo, 1e-12)
    if bands is None:
        bands = max(1, int(round(np.sqrt(extent.max() / extent.min()))))
    if bands == 1:
        return np.clip((turned[faces] - lo) / extent, 0.0, 1.0)
    if extent[1] > extent[0]:  # the long side along u: a quarter turn (a mirror would flip the winding)
        turned = turned @ np.array([[0.0, 1.0], [-1.0, 0.0]])
        lo, hi = turned[ids].min(axis=0), turned[ids].max(axis=0)
        extent = np.maximum(hi - lo, 1e-12)
    corners = turned[faces]  # (M, 3, 2)
    # each face in the band of its centroid; a band's faces reach past its cut by up to an edge
    band = np.clip(((corners[:, :, 0].mean(axis=1) - lo[0]) / extent[0] * bands).astype(np.int64), 0, bands - 1)
    start = np.array([corners[band == b, :, 0].min() if np.any(band == b) else 0.0 for b in range(bands)])
    width = max(float(corners[band == b, :, 0].max() - start[b]) for b in range(bands) if np.any(band == b))
    slot = 1.0 / bands
    # one scale for every band along u and one along v: the texel is the same on all of the ground
    su, sv = (1.0 - 2 * BAND_GUTTER) / width, (slot - 2 * BAND_GUTTER) / extent[1]
    u = BAND_GUTTER + (corners[:, :, 0] - start[band][:, None]) * su
    v = band[:, None] * slot + BAND_GUTTER + (corners[:, :, 1] - lo[1]) * sv
    return np.clip(np.stack([u, v], axis=2), 0.0, 1.0)


def write_obj(path, vertices, faces, corner_uv, header: str = "terrain from sparse COLMAP points (Thermal Twin)"):
    """OBJ with face-corner UVs (M, 3, 2), each distinct UV written once (written here: trimesh
    would reorder vertices)."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    flat = np.ascontiguousarray(np.asarray(corner_uv, np.float64).reshape(-1, 2))
    # one vt per distinct (vertex, UV): corners sorted by the vertex, then the UV's bits (integer
    # keys: np.unique(axis=0) on the float rows took 5 s for a million faces)
    bits = flat.view(np.int64)
    order = np.lexsort((bits[:, 1], bits[:, 0], faces.ravel()))
    step = np.ones(len(order), bool)
    step[1:] = np.any(np.diff(np.column_stack([faces.ravel(), bits])[order], axis=0) != 0, axis=1)
    uv_index = np.empty(len(order), np.int64)
    uv_index[order] = np.cumsum(step) - 1
    uv = flat[order[step]]
    corners = np.column_stack([faces, uv_index.reshape(-1, 3)]) + 1
    lines = [f"# {header}"]
    # from Python lists: formatting numpy scalars one by one is ten times slower
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.asarray(vertices, np.float64).tolist()]
    lines += [f"vt {u:.7f} {v:.7f}" for u, v in uv.tolist()]
    lines += ["g terrain", "usemtl terrain"]
    lines += [f"f {a}/{ta} {b}/{tb} {c}/{tc}" for a, b, c, ta, tb, tc in corners.tolist()]
    from pathlib import Path

    from ..io.outputs import atomic_path

    with atomic_path(Path(path)) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
