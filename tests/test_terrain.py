"""Terrain from the real DJI survey's sparse points: a 2.5D mesh facing the cameras."""

import numpy as np
import pytest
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
    assert text.count("\nf ") == len(faces) and text.count("\nvt ") == len(np.unique(uv.reshape(-1, 2), axis=0))
    # read back line by line (v, vt, f v/vt): the same positions and the same UV at every corner
    from test_ortho import _obj

    v, f, vt = _obj(tmp_path / "t.obj")
    assert np.allclose(v[f[:, :, 0]], vertices[faces], atol=1e-6)
    assert np.allclose(vt[f[:, :, 1]], uv, atol=1e-7)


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


def _filled(uv, size=1024):
    """Fraction of a size^2 texture that the faces (their corner UVs) cover, rasterised by OpenCV."""
    import cv2

    image = np.zeros((size, size), np.uint8)
    cv2.fillPoly(image, list(np.round(uv * size * 16).astype(np.int32)), 1, shift=4)
    return float(image.mean())


def _texel_sides(vertices, faces, uv):
    """Per face, the ground lengths of a UV step along u and along v (the texel's two sides, up to a
    common factor): the columns of the face's map from UV to the plane z = 0 (the strips' ground:
    their heights' noise would tilt the small faces), by its Jacobian."""
    tri = vertices[faces][:, :, :2]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    du = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) / det[:, None]  # d position / d u
    dv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) / det[:, None]  # d position / d v
    return np.linalg.norm(du, axis=1), np.linalg.norm(dv, axis=1)


def _strip(rng, length, width, n, angle_deg):
    along, across = rng.uniform(0, length, n), rng.uniform(0, width, n)
    a = np.deg2rad(angle_deg)
    return np.column_stack([along * np.cos(a) - across * np.sin(a), along * np.sin(a) + across * np.cos(a),
                            rng.normal(0, 0.1, n)])


def test_terrain_uvs_fill_the_texture():
    """The real survey's terrain fills 64 % of its texture (30 % when its plane was scaled as one
    into the square), and a strip 4 times longer than wide, lying diagonally in its frame, 97 %
    (24 % scaled as one)."""
    model = read_model(dataset("dji_m2ea_nadir", "colmap_sparse"))
    centres = np.array([im.cam_from_world.centre for im in model.images.values()])
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    vertices, faces, uv = terrain_mesh(points, viewer=centres.mean(axis=0))
    assert _filled(uv) >= 0.60
    rng = np.random.default_rng(5)
    vertices, faces, uv = terrain_mesh(_strip(rng, 40, 10, 3000, 37.0), viewer=[0, 0, 50])
    assert _filled(uv) >= 0.90
    # the UVs keep the faces' winding (no face flipped in the texture)
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    assert np.all(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] > 0)


def test_a_long_strip_is_cut_into_bands_with_square_texels():
    """Strips of random length, width and direction: a strip up to 2.25 times longer than wide is
    one island stretched to the square (its texel longer along the strip by the aspect ratio);
    a longer one is cut into round(sqrt(aspect)) bands stacked in the texture, whose texels are
    within a factor 1.8 of square, the same size on all of the ground, the bands apart by their
    gutter, the texture still filled, no face flipped."""
    from thermal_twin.thermal_addon.geo.terrain import BAND_GUTTER

    rng = np.random.default_rng(11)
    for aspect in (1.6, 3.0, 4.0, 9.0, 16.0, *rng.uniform(2.5, 12.0, 3)):
        width = rng.uniform(5, 50)
        n = int(300 * aspect)
        vertices, faces, uv = terrain_mesh(_strip(rng, aspect * width, width, n, rng.uniform(0, 180)),
                                           viewer=[0, 0, 500])
        assert uv.min() >= 0 and uv.max() <= 1
        d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
        assert np.all(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] > 0), aspect
        su, sv = _texel_sides(vertices, faces, uv)
        ratio = np.median(np.maximum(su, sv) / np.minimum(su, sv))
        bands = max(1, round(np.sqrt(aspect)))
        # the footprint's rectangle is the sampled one within a few per cent
        assert ratio == pytest.approx(max(aspect / bands**2, bands**2 / aspect), rel=0.12), (aspect, ratio)
        assert ratio <= 1.8 * 1.12 or bands == 1
        assert np.percentile(su, 95) / np.percentile(su, 5) < 1.05  # one texel size on all of the ground
        assert _filled(uv, 512) >= 0.85, (aspect, _filled(uv, 512))
        if bands > 1:
            # each face's corners in one band's slot of the texture, with the gutter kept
            slot = np.floor(uv[:, :, 1].mean(axis=1) * bands)
            assert len(np.unique(slot)) == bands
            low, high = slot / bands + BAND_GUTTER, (slot + 1) / bands - BAND_GUTTER
            assert np.all((uv[:, :, 1] >= low[:, None] - 1e-9) & (uv[:, :, 1] <= high[:, None] + 1e-9))


@pytest.mark.blender
def test_a_banded_terrain_bakes_what_one_island_bakes(tmp_path):
    """The real flight's terrain cropped to a strip 4.4 times longer than wide, baked from the 33
    real views twice: cut into its two bands, and as one island stretched to the square. Read
    back by OpenCV at each face's centroid, the two twins agree on the faces along the cut as
    well as on all the others: the cut leaves no seam."""
    import cv2
    from conftest import real_survey

    from thermal_twin.thermal_addon.app.cli import main
    from thermal_twin.thermal_addon.geo.terrain import footprint_uv, plane_frame

    model = read_model(dataset("dji_m2ea_nadir", "colmap_sparse"))
    centres = np.array([im.cam_from_world.centre for im in model.images.values()])
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    centre, axes = plane_frame(points, centres.mean(axis=0))
    local = (points - centre) @ axes.T
    _, _, vt = np.linalg.svd(local[:, :2] - local[:, :2].mean(axis=0))  # the flight's long axis
    along, across = local[:, :2] @ vt[0], local[:, :2] @ vt[1]
    strip = points[np.abs(across - np.median(across)) < np.ptp(along) / 4.4 / 2]
    vertices, faces, banded = terrain_mesh(strip, viewer=centres.mean(axis=0))
    slot = np.floor(banded[:, :, 1].mean(axis=1) * 2)
    assert set(np.unique(slot)) == {0.0, 1.0}  # two bands
    centre, axes = plane_frame(vertices, centres.mean(axis=0))
    single = footprint_uv(((vertices - centre) @ axes.T)[:, :2], faces, bands=1)
    res = 512
    twins = {}
    for name, uv in (("banded", banded), ("single", single)):
        write_obj(tmp_path / f"{name}.obj", vertices, faces, uv)
        survey = real_survey(tmp_path, f'resolution = {res}\nengine = "projection"')
        survey.write_text(survey.read_text().replace('mesh = "terrain.obj"', f'mesh = "{name}.obj"'))
        assert main(["bake", str(survey), "--out", str(tmp_path / name)]) == 0
        temp = cv2.imread(str(tmp_path / name / "temperature.exr"), cv2.IMREAD_UNCHANGED)
        temp = temp if temp.ndim == 2 else temp[..., 2]
        at = uv.mean(axis=1)  # each face's centroid; OpenCV's rows run top-down, v up
        twins[name] = temp[res - 1 - np.clip((at[:, 1] * res).astype(int), 0, res - 1),
                           np.clip((at[:, 0] * res).astype(int), 0, res - 1)]
    # the faces along the cut: a vertex shared with a face of the other band
    other = [set(faces[slot == b].ravel()) for b in (1.0, 0.0)]
    on_cut = np.array([bool(set(f) & other[int(s)]) for f, s in zip(faces, slot)])
    diff = np.abs(twins["banded"] - twins["single"])
    ok = np.isfinite(diff)
    assert on_cut.sum() > 40 and ok[on_cut].mean() > 0.5 and ok.mean() > 0.8
    cut, rest = np.median(diff[on_cut & ok]), np.median(diff[~on_cut & ok])
    print(f"{on_cut.sum()} faces along the cut: the twins {cut:.3f} C apart there (median), {rest:.3f} C elsewhere")
    assert cut <= 1.5 * rest + 0.02, (cut, rest)
