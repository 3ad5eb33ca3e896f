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
