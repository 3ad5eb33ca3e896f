"""The dense surface (geo/dsm.py) against an analytic truth: a rolling ground with a 6 x 6 x 4 m box
on it, seen from 40 m by four nadir views through an OPENCV camera with distortion.

The images are rendered here by trimesh's ray caster through pycolmap's camera model, not by the
code under test; the ground and the box's top carry a random texture in world x, y (what SGBM
matches). The prior is a sparse terrain of points on the ground alone, so it misses the box by
4 m: the DSM must find the box from the pictures and keep the ground."""

import numpy as np
import pycolmap
import pytest
import trimesh

from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.camera.models import Camera
from thermal_twin.thermal_addon.geo import dsm
from thermal_twin.thermal_addon.geo.reconstruct import equalised_for_features
from thermal_twin.thermal_addon.io.colmap import ColmapImage, ColmapModel, ColmapPoints

W, H = 320, 256
PARAMS = (300.0, 301.0, 160.5, 128.5, -0.2, 0.02, 0.001, -0.0005)  # fx, fy, cx, cy, k1, k2, p1, p2
BOX = (np.array([-3.0, -3.0]), np.array([3.0, 3.0]), 4.0)  # x, y corners and height over the ground's 0
CENTRES = [(-8.0, -1.0, 40.0), (0.0, -1.0, 40.5), (8.0, -1.5, 39.5), (0.5, 8.0, 40.0)]


def ground_z(x, y):
    return 0.6 * np.sin(x / 6.0) * np.cos(y / 7.0)


def _texture():
    """A random field over world x, y (0.2 m cells, smoothed over ~0.5 m): the surface's values."""
    import cv2

    rng = np.random.default_rng(7)
    grid = cv2.GaussianBlur(rng.normal(0, 1, (400, 400)).astype(np.float32), (0, 0), 2.5)

    def cell(t):
        return np.clip(((t + 40) / 0.2).astype(int), 0, 399)

    return lambda x, y: grid[cell(y), cell(x)]


def _scene():
    n = 161
    gx, gy = np.meshgrid(np.linspace(-40, 40, n), np.linspace(-40, 40, n))
    vertices = np.column_stack([gx.ravel(), gy.ravel(), ground_z(gx, gy).ravel()])
    a = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None]).ravel()
    faces = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    ground = trimesh.Trimesh(vertices, faces, process=False)
    (x0, y0), (x1, y1), h = BOX
    box = trimesh.creation.box(bounds=[[x0, y0, -1.0], [x1, y1, h]])
    return trimesh.util.concatenate([ground, box])


def _pose(centre, tilt_deg):
    t = np.radians(tilt_deg)
    down = np.diag([1.0, -1.0, -1.0])
    tilt = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    rotation = tilt @ down
    return Rigid3(rotation, -rotation @ np.asarray(centre, np.float64))


def _render(scene, pose, texture):
    camera = pycolmap.Camera(model="OPENCV", width=W, height=H, params=list(PARAMS))
    xs, ys = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    xy = np.column_stack([xs.ravel(), ys.ravel()])
    rays = np.column_stack([camera.cam_from_img(xy), np.ones(len(xy))]) @ pose.rotation
    _, ray, loc = scene.ray.intersects_id(np.broadcast_to(pose.centre, rays.shape), rays, multiple_hits=False,
                                          return_locations=True)
    image = np.zeros(len(xy))
    top = loc[:, 2] > BOX[2] - 1e-6
    side = (~top) & (loc[:, 2] > ground_z(loc[:, 0], loc[:, 1]) + 1e-3)
    image[ray] = np.where(top, texture(loc[:, 0] + 17.0, loc[:, 1]), texture(loc[:, 0], loc[:, 1]))
    image[ray[side]] = texture(loc[side, 2] * 3.0, loc[side, 0] + loc[side, 1])  # walls: a texture of their own
    return image.reshape(H, W)


@pytest.fixture(scope="module")
def surface():
    scene, texture = _scene(), _texture()
    camera = Camera("OPENCV", W, H, PARAMS)
    poses = [_pose(c, tilt) for c, tilt in zip(CENTRES, (2.0, -1.5, 1.0, -2.5))]
    empty = np.empty((0, 2)), np.empty(0, np.int64), np.empty(0, np.int64)
    images = {k + 1: ColmapImage(k + 1, f"v{k}.tif", 1, pose, *empty) for k, pose in enumerate(poses)}
    rng = np.random.default_rng(1)
    # the sparse prior: 400 points on the ground, the box ignored (as a terrain that missed it)
    px, py = rng.uniform(-16, 16, 400), rng.uniform(-14, 14, 400)
    xyz = np.column_stack([px, py, ground_z(px, py)])
    n = len(xyz)
    points = ColmapPoints(np.arange(n), xyz, np.zeros((n, 3), np.uint8), np.full(n, 0.3), np.full(n, 3),
                          np.empty(0, np.int64), np.empty(0, np.int64))
    model = ColmapModel(None, {1: camera}, images, points)
    pictures = {im.name: equalised_for_features(_render(scene, im.cam_from_world, texture)) for im in images.values()}
    return dsm.dense_surface(model, pictures)


def _cells(surface, inside):
    rows, cols = np.nonzero(np.isfinite(surface.height))
    xyz = surface.world(rows, cols, surface.height[rows, cols])
    keep = inside(xyz[:, 0], xyz[:, 1])
    return rows[keep], cols[keep], xyz[keep]


def test_the_dsm_finds_the_box_the_prior_missed(surface):
    (x0, y0), (x1, y1), h = BOX
    # the box's top, 1 m in from its edges (its walls blur a window's width of SGBM)
    rows, cols, xyz = _cells(surface, lambda x, y: (x > x0 + 1) & (x < x1 - 1) & (y > y0 + 1) & (y < y1 - 1))
    assert len(rows) > 800
    assert surface.used[rows, cols].mean() > 0.95  # the pairs agreed there, not the prior
    error = np.abs(xyz[:, 2] - h)
    # one disparity step at these baselines (8 to 11 m at 40 m, f 300) is 0.5 to 0.7 m of height
    # (surface.tolerance: 0.59 m); SGBM's sixteenth-pixel steps with the median over the pairs
    # hold the top within a tenth of a step (measured: median 0.020 m, 95 % within 0.065 m)
    assert surface.tolerance == pytest.approx(0.59, abs=0.01)
    assert np.median(error) < 0.05, np.median(error)
    assert np.percentile(error, 95) < 0.15, np.percentile(error, 95)
    prior_top = surface.world(rows, cols, surface.prior[rows, cols])[:, 2]
    assert np.median(np.abs(prior_top - h)) > 3.5  # the prior alone misses it (the test can fail)


def test_the_dsm_keeps_the_ground(surface):
    (x0, y0), (x1, y1), _ = BOX
    # the ground 2 m or more from the box (its walls occlude a strip beside them in some views)
    rows, cols, xyz = _cells(surface, lambda x, y: ((x < x0 - 2) | (x > x1 + 2) | (y < y0 - 2) | (y > y1 + 2))
                             & (np.abs(x) < 12) & (np.abs(y) < 10))
    assert len(rows) > 20000
    error = np.abs(xyz[:, 2] - ground_z(xyz[:, 0], xyz[:, 1]))
    assert surface.used[rows, cols].mean() > 0.95
    # measured: median 0.041 m, 95 % within 0.13 m (a fifth of a disparity step); the strip
    # beside the walls is the worst (+0.06 m): what one view sees there the other cannot
    assert abs(np.median(xyz[:, 2] - ground_z(xyz[:, 0], xyz[:, 1]))) < 0.02  # no bias (measured 0.006 m)
    assert np.median(error) < 0.08, np.median(error)
    assert np.percentile(error, 95) < 0.25, np.percentile(error, 95)


def test_the_dsm_mesh_is_the_heightfield(surface, tmp_path):
    vertices, faces, uv = dsm.surface_mesh(surface)
    assert len(vertices) == np.isfinite(surface.height).sum()
    assert uv.min() >= 0 and uv.max() <= 1 + 1e-12
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(normals @ surface.axes[2] > 0)  # 2.5D, every face towards the cameras
    # about two triangles per cell, each of half a cell's area in the plane
    area = np.abs(np.cross((tri[:, 1] - tri[:, 0]) @ surface.axes[:2].T, (tri[:, 2] - tri[:, 0]) @ surface.axes[:2].T))
    assert np.allclose(area / 2, surface.cell ** 2 / 2, rtol=1e-6)


def test_the_dsm_of_the_real_flight_meets_its_sparse_points(tmp_path):
    """The first 8 shots of the real DJI flight (one leg, 12 pairs), against the shared COLMAP
    model's reliable points (pycolmap's triangulation, not used by the matching; the model cut
    to these frames): in the cells whose height is the pairs' own (not the prior's), the points
    lie within 2.5 ground sampling distances of the surface at the median (measured 1.53) and 9
    at the 90th percentile (5.9)."""
    from conftest import dji_frames, dji_model_of

    from thermal_twin.thermal_addon.geo.terrain import reliable_points
    from thermal_twin.thermal_addon.io.colmap import read_model

    images = dji_frames(tmp_path / "images", 8)
    model = read_model(dji_model_of(images, tmp_path / "model"))  # its images are named .png
    pictures = dsm.model_pictures(model, images)
    assert len(pictures) == 8  # found by stem
    surface = dsm.dense_surface(model, pictures)
    assert len(surface.pairs) == 12
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    local = (points - surface.centre) @ surface.axes.T
    rows = np.rint((local[:, 1] - surface.origin[1]) / surface.cell).astype(int)
    cols = np.rint((local[:, 0] - surface.origin[0]) / surface.cell).astype(int)
    inside = (rows >= 0) & (rows < surface.height.shape[0]) & (cols >= 0) & (cols < surface.height.shape[1])
    inside[inside] &= surface.used[rows[inside], cols[inside]]
    assert inside.sum() > 1500  # 2,130 of the 2,207 reliable points
    height, own = surface.height_at(points[inside])
    error = np.abs(height - own) / surface.cell
    # NaN beside the rim of the footprint and its holes, where a bilinear cell is outside (1.5 %)
    assert np.isfinite(error).mean() > 0.95
    error = error[np.isfinite(error)]
    assert np.median(error) < 2.5, np.median(error)
    assert np.percentile(error, 90) < 9.0, np.percentile(error, 90)
