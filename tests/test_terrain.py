"""Terrain from the real DJI survey's sparse points: a 2.5D mesh facing the cameras."""

import numpy as np
from conftest import dataset

from thermal_twin.thermal_addon.geo.terrain import reliable_points, terrain_mesh, write_obj
from thermal_twin.thermal_addon.io.colmap import read_model


def test_terrain_from_the_real_survey(tmp_path):
    model = read_model(dataset("dji_m2ea_nadir", "colmap_sparse"))
    centres = np.array([im.cam_from_world.centre for im in model.images.values()])
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    assert 5000 < len(points) <= len(model.points)
    vertices, faces, uv = terrain_mesh(points, viewer=centres.mean(axis=0))
    assert len(faces) > 1.5 * len(vertices)  # a triangulated sheet: about two faces per vertex
    assert uv.min() >= 0 and uv.max() <= 1 + 1e-12
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # 2.5D: every face is counter-clockwise seen from the drone's side of the ground plane ...
    from thermal_twin.thermal_addon.geo.terrain import plane_frame

    _, axes = plane_frame(vertices, centres.mean(axis=0))
    assert np.all(normals @ axes[2] > 0)
    # ... and all but the steep ones (walls, trees: a few per cent) face the drone itself
    to_cameras = centres.mean(axis=0) - tri.mean(axis=1)
    assert np.mean(np.einsum("ij,ij->i", normals, to_cameras) > 0) > 0.9
    # every reliable point is a vertex, so the mesh passes through the reconstruction
    assert len(vertices) == len(np.unique(points, axis=0))
    write_obj(tmp_path / "t.obj", vertices, faces, uv)
    text = (tmp_path / "t.obj").read_text()
    assert text.count("\nf ") == len(faces) and text.count("\nvt ") == len(uv)


def test_terrain_faces_the_viewer_whatever_the_frame():
    """The same ground seen from above, in the model's frame and mirrored in each axis: SVD hands
    back left-handed axes for some of these, and the faces must still face the cameras (one of two
    init runs on the real flight once made a terrain facing away, and the twin came out empty)."""
    rng = np.random.default_rng(3)
    ground = np.column_stack([rng.uniform(-5, 5, 400), rng.uniform(-3, 3, 400), rng.normal(0, 0.05, 400)])
    viewer = np.array([0.5, -0.2, 30.0])
    for mirror in ([1, 1, 1], [-1, 1, 1], [1, -1, 1], [1, 1, -1], [-1, -1, -1]):
        m = np.array(mirror, float)
        vertices, faces, _ = terrain_mesh(ground * m, viewer=viewer * m)
        tri = vertices[faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        to_viewer = viewer * m - tri.mean(axis=1)
        assert np.all(np.einsum("ij,ij->i", normals, to_viewer) > 0), mirror


def _filled(uv, faces, size=1024):
    """Fraction of a size^2 texture that the faces cover, rasterised by OpenCV."""
    import cv2

    image = np.zeros((size, size), np.uint8)
    cv2.fillPoly(image, list(np.round(uv[faces] * size * 16).astype(np.int32)), 1, shift=4)
    return float(image.mean())


def test_terrain_uvs_fill_the_texture():
    """The real survey's terrain fills 64 % of its texture (30 % when its plane was scaled as one
    into the square), and a strip 4 times longer than wide, lying diagonally in its frame, 97 %
    (24 % scaled as one)."""
    model = read_model(dataset("dji_m2ea_nadir", "colmap_sparse"))
    centres = np.array([im.cam_from_world.centre for im in model.images.values()])
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    vertices, faces, uv = terrain_mesh(points, viewer=centres.mean(axis=0))
    assert _filled(uv, faces) >= 0.60
    rng = np.random.default_rng(5)
    along, across = rng.uniform(0, 40, 3000), rng.uniform(0, 10, 3000)
    a = np.deg2rad(37.0)
    strip = np.column_stack([along * np.cos(a) - across * np.sin(a), along * np.sin(a) + across * np.cos(a),
                             rng.normal(0, 0.1, 3000)])
    vertices, faces, uv = terrain_mesh(strip, viewer=[0, 0, 50])
    assert _filled(uv, faces) >= 0.90
    # the UVs keep the faces' winding (no face flipped in the texture)
    d1, d2 = uv[faces[:, 1]] - uv[faces[:, 0]], uv[faces[:, 2]] - uv[faces[:, 0]]
    assert np.all(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] > 0)
