"""The minimal IFC's geometry from a surface denser than a BIM model needs (a dense surface of
millions of faces): decimated to the budget, read back by IfcOpenShell's own geometry engine."""

from types import SimpleNamespace

import numpy as np


def _heightfield(n, x0, rng):
    """A rolling ground of n x n cells from x = x0, two triangles a cell (2 n^2 faces)."""
    xs, ys = np.meshgrid(np.linspace(x0, x0 + 20, n + 1), np.linspace(0, 20, n + 1))
    zs = np.sin(xs / 3.0) + 0.5 * np.cos(ys / 2.0) + rng.normal(0, 0.01, xs.shape)
    vertices = np.column_stack([xs.ravel(), ys.ravel(), zs.ravel()])
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    a = (j * (n + 1) + i).ravel()
    faces = np.concatenate([np.column_stack([a, a + 1, a + n + 2]), np.column_stack([a, a + n + 2, a + n + 1])])
    return vertices, faces


def test_a_dense_surface_is_decimated_into_the_ifc_and_stays_on_the_surface(tmp_path):
    import ifcopenshell
    import ifcopenshell.geom
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from thermal_twin.thermal_addon.report.ifc import write_minimal

    rng = np.random.default_rng(4)
    meshes = {"ground": _heightfield(150, 0.0, rng), "field": _heightfield(60, 20.0, rng)}  # 45,000 + 7,200 faces
    comps = [SimpleNamespace(name=k, type="ground") for k in meshes]
    written = write_minimal(tmp_path / "inspection.ifc", comps, {}, meshes, max_triangles=6000)
    assert written["from_triangles"] == 52_200 and written["triangles"] <= 6000 and written["cell"] > 0
    model = ifcopenshell.open(str(tmp_path / "inspection.ifc"))
    # welded: one vertex a clustering cell, no two at one place (a heightfield has about half as
    # many vertices as triangles; each kept triangle's own original corners made 1.9 times as many)
    for faces in model.by_type("IfcTriangulatedFaceSet"):
        coords = np.asarray(faces.Coordinates.CoordList)
        assert len(np.unique(coords, axis=0)) == len(coords) < 0.6 * len(faces.CoordIndex)
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)  # in metres (IfcOpenShell converts from the file's millimetres)
    got = {}
    for proxy in model.by_type("IfcBuildingElementProxy"):
        shape = ifcopenshell.geom.create_shape(settings, proxy)
        got[proxy.Name] = (np.asarray(shape.geometry.verts, float).reshape(-1, 3),
                           np.asarray(shape.geometry.faces, int).reshape(-1, 3))
    assert set(got) == {"ground", "field"}
    assert sum(len(f) for _, f in got.values()) == written["triangles"]
    # each component keeps its share, and every vertex lies on (within a clustering cell of) its
    # own original surface, which the decimated one spans
    for name, (verts, faces) in got.items():
        original = trimesh.Trimesh(*meshes[name], process=False)
        assert len(faces) >= 0.5 * 6000 * len(meshes[name][1]) / 52_200
        # the original surface's height straight under each vertex (embree, from above)
        inside = np.all((verts[:, :2] > original.bounds[0, :2]) & (verts[:, :2] < original.bounds[1, :2]), axis=1)
        origins = np.column_stack([verts[inside, :2], np.full(inside.sum(), 100.0)])
        _, ray, loc = RayMeshIntersector(original).intersects_id(
            origins, np.tile([0.0, 0.0, -1.0], (len(origins), 1)), multiple_hits=False, return_locations=True)
        assert len(ray) > 0.95 * len(origins)
        height = np.abs(verts[inside][ray, 2] - loc[:, 2])
        assert height.max() < written["cell"], (name, height.max(), written["cell"])
        lo, hi = original.bounds
        assert np.all(np.abs(verts.min(axis=0) - lo) < 2 * written["cell"])
        assert np.all(np.abs(verts.max(axis=0) - hi) < 2 * written["cell"])
        # the area kept but for the border: a border vertex moves to its cell's mean, inwards by
        # less than a cell, so each 20 m side loses at most two cells
        area = trimesh.Trimesh(verts, faces, process=False).area
        shrink = ((20 - 2 * written["cell"]) / 20) ** 2
        assert shrink < area / original.area < 1.02, (name, area / original.area, shrink)
    # under the budget nothing is touched
    small = {"ground": _heightfield(10, 0.0, rng)}
    written = write_minimal(tmp_path / "small.ifc", comps[:1], {}, small, max_triangles=6000)
    assert written == {"triangles": 200, "from_triangles": 200, "cell": None}


def test_a_dense_mesh_is_decimated_into_the_glb_with_its_uvs(blender, tmp_path):
    """The viewer GLB of a mesh over the budget: read back by trimesh, at most the budget's
    triangles, every vertex within a clustering cell of the original surface (embree from above),
    the UVs the original corners had (so the false colours land where they were); under the
    budget the mesh goes out whole."""
    import bpy
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from thermal_twin.thermal_addon.scene.viewer_export import export_false_colour_glb

    rng = np.random.default_rng(8)
    vertices, faces = _heightfield(120, 0.0, rng)  # 28,800 faces
    mesh = bpy.data.meshes.new("dense")
    mesh.from_pydata(vertices.tolist(), [], faces.tolist())
    layer = mesh.uv_layers.new(name="UVMap")
    uv = (vertices[faces][:, :, :2] / 20.0).astype(np.float32)  # the plan view scaled to the square
    layer.data.foreach_set("uv", uv.ravel())
    obj = bpy.data.objects.new("dense", mesh)
    bpy.context.scene.collection.objects.link(obj)
    texture = np.tile(np.linspace(0.0, 30.0, 64), (64, 1))  # warmer to the east (u)
    note = export_false_colour_glb(tmp_path / "twin.glb", obj, texture, 0.0, 30.0, "UVMap", max_triangles=3000)
    assert "decimated for viewers from 28,800 to 3,000" in note
    glb = trimesh.load(str(tmp_path / "twin.glb"), force="mesh", process=False)
    assert 1000 < len(glb.faces) <= 3000
    # glTF is y-up: Blender's exporter turns z-up into y-up (x, z, -y)
    got = np.column_stack([glb.vertices[:, 0], -glb.vertices[:, 2], glb.vertices[:, 1]])
    original = trimesh.Trimesh(vertices, faces, process=False)
    origins = np.column_stack([got[:, :2], np.full(len(got), 100.0)])
    _, ray, loc = RayMeshIntersector(original).intersects_id(origins, np.tile([0.0, 0.0, -1.0], (len(got), 1)),
                                                             multiple_hits=False, return_locations=True)
    assert len(ray) > 0.95 * len(got)
    cell = 20.0 / np.sqrt(3000 / 2)  # decimate's first cell for this area: the budget's vertex spacing
    assert np.abs(got[ray, 2] - loc[:, 2]).max() < 2 * cell
    # the UVs are the original corners' (u = x / 20 there): after the snapping a vertex's u is
    # within a couple of cells' span of its own x / 20
    glb_uv = np.asarray(glb.visual.uv)
    assert np.percentile(np.abs(glb_uv[:, 0] - got[:, 0] / 20.0), 99) < 2 * cell / 20.0
    note = export_false_colour_glb(tmp_path / "whole.glb", obj, texture, 0.0, 30.0, "UVMap")
    assert "decimated" not in note
    assert len(trimesh.load(str(tmp_path / "whole.glb"), force="mesh", process=False).faces) == 28_800
