"""A mesh object's triangles as numpy arrays (world coordinates) and their component ids."""

from contextlib import contextmanager

import numpy as np

from .components import face_ids

_held: dict | None = None  # the arrays read inside arrays_held(), by object, transform and what


@contextmanager
def arrays_held():
    """Inside the block each object's triangles, UVs and component ids are read from Blender once
    and handed out read-only: a twin's outputs read the same mesh's arrays some ten times (the
    statistics, the page, the GLB, the IFC), and a dense surface of two million faces takes about
    a second a read. The meshes must not change inside; a moved object is read again."""
    global _held
    outer = _held
    if _held is None:
        _held = {}
    try:
        yield
    finally:
        _held = outer


def _once(obj, what, read):
    if _held is None:
        return read()
    key = (obj.as_pointer(), obj.data.as_pointer(), tuple(map(tuple, obj.matrix_world)), what)
    if key not in _held:
        arrays = read()
        for a in arrays if isinstance(arrays, tuple) else (arrays,):
            a.setflags(write=False)
        _held[key] = arrays
    return _held[key]


def world_triangles(obj):
    """(vertices (n, 3) world, triangles (m, 3)) of the object's loop triangles."""
    return _once(obj, "world", lambda: _world_triangles(obj))


def _world_triangles(obj):
    mesh = obj.data
    mesh.calc_loop_triangles()
    verts = np.empty(len(mesh.vertices) * 3, np.float64)
    mesh.vertices.foreach_get("co", verts)
    verts = verts.reshape(-1, 3)
    m = np.array(obj.matrix_world, np.float64)
    verts = verts @ m[:3, :3].T + m[:3, 3]
    tris = np.empty(len(mesh.loop_triangles) * 3, np.int64)
    mesh.loop_triangles.foreach_get("vertices", tris)
    return verts, tris.reshape(-1, 3)


def triangle_uvs(obj, uv_name: str) -> np.ndarray:
    """(m, 3, 2) UVs of each loop triangle's corners, in the order world_triangles uses."""
    return _once(obj, ("uv", uv_name), lambda: _triangle_uvs(obj, uv_name))


def _triangle_uvs(obj, uv_name: str) -> np.ndarray:
    mesh = obj.data
    mesh.calc_loop_triangles()
    loops = np.empty(len(mesh.loop_triangles) * 3, np.int64)
    mesh.loop_triangles.foreach_get("loops", loops)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers[uv_name].data.foreach_get("uv", uv)
    return uv.reshape(-1, 2)[loops].reshape(-1, 3, 2).astype(np.float64)


def triangle_components(obj):
    """Component id of each loop triangle, in the order world_triangles uses."""
    return _once(obj, "components", lambda: _triangle_components(obj))


def _triangle_components(obj):
    mesh = obj.data
    mesh.calc_loop_triangles()
    poly = np.empty(len(mesh.loop_triangles), np.int64)
    mesh.loop_triangles.foreach_get("polygon_index", poly)
    return face_ids(mesh)[poly]


def component_meshes(obj, components) -> dict:
    """{component name: (vertices, triangles)} of the faces tagged with each component."""
    verts, tris = world_triangles(obj)
    labels = triangle_components(obj)
    out = {}
    for c in components:
        used, inverse = np.unique(tris[labels == c.id], return_inverse=True)
        out[c.name] = (verts[used], inverse.reshape(-1, 3))
    return out


def component_areas(obj) -> dict:
    """{component id: surface area in m^2} of the object's faces (world scale)."""
    verts, tris = world_triangles(obj)
    a = verts[tris]
    area = 0.5 * np.linalg.norm(np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0]), axis=1)
    labels = triangle_components(obj)
    ids, inverse = np.unique(labels, return_inverse=True)
    return dict(zip(ids.tolist(), np.bincount(inverse, weights=area).tolist()))


def bake_triangles(obj, uv_name: str):
    """The object's loop triangles as Cycles bakes them (texel_raster.TriangleMesh): corner UVs of
    uv_name, world positions, world corner normals (Blender's own: sharp edges and custom normals
    included), which faces are smooth, and each triangle's component id."""
    from ..bake.texel_raster import TriangleMesh

    mesh = obj.data
    verts, tris = world_triangles(obj)
    loops = np.empty(len(mesh.loop_triangles) * 3, np.int64)
    mesh.loop_triangles.foreach_get("loops", loops)
    poly = np.empty(len(mesh.loop_triangles), np.int64)
    mesh.loop_triangles.foreach_get("polygon_index", poly)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers[uv_name].data.foreach_get("uv", uv)
    corner = np.empty(len(mesh.loops) * 3, np.float32)
    mesh.corner_normals.foreach_get("vector", corner)
    m = np.array(obj.matrix_world, np.float64)
    normal_matrix = np.linalg.inv(m[:3, :3]).T  # normals go by the inverse transpose
    corner = corner.reshape(-1, 3).astype(np.float64) @ normal_matrix.T
    smooth = np.empty(len(mesh.polygons), bool)
    mesh.polygons.foreach_get("use_smooth", smooth)
    loops = loops.reshape(-1, 3)
    if np.linalg.det(m[:3, :3]) < 0:  # a mirroring transform turns the triangles' winding, not their front
        loops, tris = loops[:, ::-1], tris[:, ::-1]
    return TriangleMesh(uv.reshape(-1, 2)[loops], verts[tris], corner[loops], smooth[poly], face_ids(mesh)[poly])


def fill_triangles(mesh, vertices: np.ndarray, triangles: np.ndarray):
    """An empty mesh filled with these triangles through foreach_set: from_pydata's Python lists
    took about a second for a 300,000-triangle viewer mesh. Loop k is corner k % 3 of triangle
    k // 3, as from_pydata orders them (per-corner layers, UVs, follow that order)."""
    vertices = np.asarray(vertices, np.float32).reshape(-1, 3)
    triangles = np.asarray(triangles, np.int32).reshape(-1, 3)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.ravel())
    mesh.loops.add(3 * len(triangles))
    mesh.loops.foreach_set("vertex_index", triangles.ravel())
    mesh.polygons.add(len(triangles))
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * len(triangles), 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    return mesh

