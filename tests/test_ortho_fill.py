"""The orthomosaic where the twin has no texel: each pixel from the most nadir view that sees it
through the surface (ortho.fill_from_views), on a scene with an analytic truth.

The truth: a ground plane z = 0 far larger than the twin, at 10 + 0.2 x + 0.1 y C, and a 2 x 2 x 3 m
box on it (30 C on top, 25 C on its sides). The images are rendered here by trimesh's ray caster
through pycolmap's camera model (OPENCV, with distortion), not by the code under test. The twin
is the box and a ground patch with a hole in it, smaller than the views' footprints; its texture
holds a value (99 C) on one strip only. The footprints are computed here too: the image corners
through pycolmap onto the true ground, united with shapely."""

import numpy as np
import pycolmap
import pytest
import shapely
import trimesh
from shapely.geometry import Polygon
from shapely.ops import unary_union

from thermal_twin.thermal_addon.bake.edge_weights import SceneRays
from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.camera.models import Camera
from thermal_twin.thermal_addon.geo.georeference import Similarity
from thermal_twin.thermal_addon.geo.ortho import (
    fill_from_views,
    filled_surface,
    footprint_corners,
    grid_for,
    mesh_bounds,
    orthophoto,
    union_bounds,
    views_gsd,
)

W, H = 160, 128
PARAMS = (100.0, 101.0, 80.5, 63.5, -0.08, 0.01, 0.0005, -0.0003)  # fx, fy, cx, cy, k1, k2, p1, p2
BOX = (np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 3.0]))
HOLE = (3.0, 5.0, -5.0, -3.0)  # x0, x1, y0, y1 of the twin's hole (local units)
VALUED_X = -3.0  # the twin's texture holds 99 C where the patch's x < this
# reconstruction -> CRS: scale 2, 30 degrees about z, a UTM-like offset
ANGLE = np.radians(30.0)
ROT = np.array([[np.cos(ANGLE), -np.sin(ANGLE), 0.0], [np.sin(ANGLE), np.cos(ANGLE), 0.0], [0.0, 0.0, 1.0]])
TRANSFORM = Similarity(2.0, ROT, np.array([512000.0, 5401000.0, 100.0]))


def ground_c(x, y):
    return 10.0 + 0.2 * x + 0.1 * y


def _look_down(centre, tilt_deg: float, heading_deg: float) -> Rigid3:
    """cam_from_world of a camera at centre looking down, tilted about its x axis, turned about z."""
    t, h = np.radians(tilt_deg), np.radians(heading_deg)
    down = np.diag([1.0, -1.0, -1.0])  # camera z along world -z, x along world x
    tilt = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    turn = np.array([[np.cos(h), np.sin(h), 0], [-np.sin(h), np.cos(h), 0], [0, 0, 1]])
    rotation = tilt @ down @ turn
    return Rigid3(rotation, -rotation @ np.asarray(centre, np.float64))


POSES = [_look_down((-3.0, -2.0, 12.0), 3.0, 0.0), _look_down((3.0, -2.0, 12.0), -4.0, 10.0),
         _look_down((3.0, 2.5, 12.5), 5.0, -8.0), _look_down((-3.0, 2.0, 11.5), -2.0, 5.0)]


def _truth_scene():
    """The truth's triangles (a 200 m ground plate and the box) and each triangle's temperature
    (None: the ground's field)."""
    plate = trimesh.Trimesh([[-100, -100, 0], [100, -100, 0], [100, 100, 0], [-100, 100, 0]], [[0, 1, 2], [0, 2, 3]])
    box = trimesh.creation.box(bounds=np.stack(BOX))
    scene = trimesh.util.concatenate([plate, box])
    on_top = np.isclose(scene.triangles_center[:, 2], BOX[1][2])
    kind = np.where(np.arange(len(scene.faces)) < 2, 0, np.where(on_top, 1, 2))  # 0 ground, 1 top, 2 sides
    return scene, kind


def _render(pose: Rigid3):
    """The view's image (H, W) in C: each pixel centre's ray through pycolmap's camera into the truth."""
    scene, kind = _truth_scene()
    camera = pycolmap.Camera(model="OPENCV", width=W, height=H, params=list(PARAMS))
    xs, ys = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    xy = np.column_stack([xs.ravel(), ys.ravel()])
    rays = np.column_stack([camera.cam_from_img(xy), np.ones(len(xy))]) @ pose.rotation  # world = R^T cam
    origin = pose.centre
    tri, ray, loc = scene.ray.intersects_id(np.broadcast_to(origin, rays.shape), rays, multiple_hits=False,
                                            return_locations=True)
    image = np.full(len(xy), np.nan)
    k = kind[tri]
    image[ray] = np.where(k == 0, ground_c(loc[:, 0], loc[:, 1]), np.where(k == 1, 30.0, 25.0))
    return image.reshape(H, W)


def _twin():
    """The twin's mesh: the box and a 12 x 12 ground patch of 0.5 m cells less the hole, with
    planar UVs over the patch (the box's at a texel of no value)."""
    step = 0.5
    n = int(12 / step)
    gx, gy = np.meshgrid(np.linspace(-6, 6, n + 1), np.linspace(-6, 6, n + 1))
    vertices = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    faces = []
    for j in range(n):
        for i in range(n):
            cx, cy = -6 + (i + 0.5) * step, -6 + (j + 0.5) * step
            if HOLE[0] < cx < HOLE[1] and HOLE[2] < cy < HOLE[3]:
                continue
            if abs(cx) < 1 and abs(cy) < 1:  # under the box
                continue
            a = j * (n + 1) + i
            faces += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    box = trimesh.creation.box(bounds=np.stack(BOX))
    uv = np.column_stack([(vertices[:, 0] + 6) / 12, (vertices[:, 1] + 6) / 12])
    vertices = np.vstack([vertices, box.vertices])
    faces = np.vstack([np.array(faces), box.faces + (n + 1) ** 2])
    uv = np.vstack([uv, np.full((len(box.vertices), 2), 0.99)])  # a texel of no value
    return vertices, faces, uv


@pytest.fixture(scope="module")
def filled():
    vertices, faces, uv = _twin()
    rays = SceneRays(vertices, faces)
    camera = Camera("OPENCV", W, H, PARAMS)
    views = [(camera, pose) for pose in POSES]
    images = [_render(pose) for pose in POSES]
    texture = np.full((64, 64), np.nan, np.float32)
    texture[:, : int(64 * (VALUED_X + 6) / 12)] = 99.0  # Blender rows: row = v; columns: u = (x + 6) / 12
    counts = np.where(np.isfinite(texture), 3.0, np.nan).astype(np.float32)
    feet = footprint_corners(views, TRANSFORM, TRANSFORM.translation[2])
    bounds = union_bounds(mesh_bounds(vertices, TRANSFORM), (*feet.min(axis=0), *feet.max(axis=0)))
    grid = grid_for(bounds, 0.25)
    twin_only = orthophoto(rays, uv[faces], TRANSFORM, grid, texture, counts)
    reads = []
    ortho = fill_from_views(twin_only, rays, TRANSFORM, views, lambda k: reads.append(k) or images[k])
    return ortho, twin_only, images, reads, rays, views


def _sees(point, pose, margin_px=0.5):
    """(whether the view sees each ground point: inside its frame by pycolmap's model and no box
    face between them, the vertical component of the unit ray from the point to the camera)."""
    box = trimesh.creation.box(bounds=np.stack(BOX))
    camera = pycolmap.Camera(model="OPENCV", width=W, height=H, params=list(PARAMS))
    to_cam = pose.centre - point
    unit = to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True)
    blocked = box.ray.intersects_any(point + 1e-6 * unit, unit)
    xy = np.asarray(camera.img_from_cam(point @ pose.rotation.T + pose.translation))
    in_frame = ((xy[:, 0] >= margin_px) & (xy[:, 1] >= margin_px) & (xy[:, 0] <= W - margin_px)
                & (xy[:, 1] <= H - margin_px))
    return ~blocked & in_frame, unit[:, 2]


def _local_centres(grid):
    """Every pixel centre as a point of the true ground (z = 0) in the reconstruction frame."""
    rows, cols = np.indices((grid.height, grid.width)).reshape(2, -1)
    e = grid.west + (cols + 0.5) * grid.gsd
    n = grid.north - (rows + 0.5) * grid.gsd
    world = np.column_stack([e, n, np.full(len(e), TRANSFORM.translation[2])])
    return (world - TRANSFORM.translation) @ ROT / TRANSFORM.scale


def _footprint_union():
    """The views' footprints on the true ground (reconstruction frame), from pycolmap's model."""
    camera = pycolmap.Camera(model="OPENCV", width=W, height=H, params=list(PARAMS))
    corners = np.array([[0, 0], [W, 0], [W, H], [0, H]], float)
    polygons = []
    for pose in POSES:
        rays = np.column_stack([camera.cam_from_img(corners), np.ones(4)]) @ pose.rotation
        origin = pose.centre
        polygons.append(Polygon(origin[:2] + (-origin[2] / rays[:, 2])[:, None] * rays[:, :2]))
    return unary_union(polygons)


def test_every_footprint_pixel_is_valued_and_true(filled):
    ortho, twin_only, images, reads, _, _ = filled
    local = _local_centres(ortho.grid)
    x, y = local[:, 0], local[:, 1]
    temp, source = ortho.temperature.ravel(), ortho.source.ravel()
    inside = shapely.contains_xy(_footprint_union(), x, y)
    on_box = (np.abs(x) <= 1.0) & (np.abs(y) <= 1.0)
    ground = inside & ~on_box
    # ground no view sees lies in the box's shadows or outside every frame (the truth's own tests)
    point = np.column_stack([x, y, np.zeros(len(x))])
    hidden = ~np.any([_sees(point, pose)[0] for pose in POSES], axis=0)
    seen_ground = ground & ~hidden
    assert seen_ground.sum() > 20000
    # every pixel some view sees is valued
    assert np.isfinite(temp[seen_ground]).mean() > 0.99, np.isfinite(temp[seen_ground]).mean()
    # and none that no view sees (the box's shadows, whose values would be made up)
    assert not np.isfinite(temp[ground & hidden]).any()
    # the twin's texels where it has them, untouched (source 0), the views elsewhere (source 1..4)
    twin = np.isfinite(twin_only.temperature.ravel())
    assert twin.sum() > 1000 and np.array_equal(temp[twin], twin_only.temperature.ravel()[twin])
    assert np.all(source[twin] == 0) and np.all(temp[twin] == 99.0)
    from_views = np.isfinite(temp) & ~twin
    assert set(np.unique(source[from_views])) == {1.0, 2.0, 3.0, 4.0}
    assert np.all(ortho.views.ravel()[from_views] == 1.0)
    assert np.array_equal(np.isnan(ortho.source), np.isnan(ortho.temperature))
    # values: the ground's field at the pixel's ground point, within 0.02 C (bilinear taps of a
    # field projectively curved over 1 px), the hole and the outside of the patch included (its
    # surface continued flat); next to the box's silhouettes no tap mixes the box in
    truth = ground_c(x, y)
    # (0.3 m clear of the box's foot: there a tap can mix its side in without a depth jump, as
    # the bake's own edge weights would let it)
    check = from_views & ground & (np.maximum(np.abs(x), np.abs(y)) > 1.3)
    error = np.abs(temp[check] - truth[check])
    assert check.sum() > 20000 and np.max(error) < 0.02, np.max(error)
    hole = check & (x > HOLE[0] + 0.3) & (x < HOLE[1] - 0.3) & (y > HOLE[2] + 0.3) & (y < HOLE[3] - 0.3)
    assert hole.sum() > 100 and np.max(np.abs(temp[hole] - truth[hole])) < 0.02
    # the box's top, which the twin has no texel for: 30 C from the views
    top = from_views & (np.abs(x) < 0.8) & (np.abs(y) < 0.8)
    assert top.sum() > 150 and np.allclose(temp[top], 30.0, atol=1e-4)
    # each view's image read once
    assert sorted(reads) == [0, 1, 2, 3]


def test_the_most_nadir_view_that_sees_it(filled):
    """Each pixel's source is, of the views that see its ground point (the truth's own occlusion
    and frame tests), the one whose ray is nearest the vertical."""
    ortho, twin_only, _, _, _, _ = filled
    local = _local_centres(ortho.grid)
    x, y = local[:, 0], local[:, 1]
    source = ortho.source.ravel()
    pick = np.flatnonzero((source >= 1) & ((np.abs(x) > 1.5) | (np.abs(y) > 1.5)))
    pick = np.random.default_rng(1).choice(pick, 3000, replace=False)
    best, best_k = np.full(len(pick), -np.inf), np.zeros(len(pick), int)
    point = np.column_stack([x[pick], y[pick], np.zeros(len(pick))])
    for k, pose in enumerate(POSES):
        sees, up = _sees(point, pose)
        better = sees & (up > best)
        best[better], best_k[better] = up[better], k + 1
    # points next to the box's shadows may lose their best view to the taps' check: leave those
    # out (their source is another view that sees them: checked by the values above)
    clear = best > -np.inf
    assert clear.sum() > 2500
    agree = source[pick][clear] == best_k[clear]
    assert agree.mean() > 0.98, agree.mean()


def test_filled_surface_continues_the_known_heights():
    """A tilted plane with a hole and a cut-away border: filled_surface puts the plane back in the
    hole (linear across the rims) and holds the edge's heights beyond it, on a coarse grid (blocks
    of 4 x 4 here) as on the pixels, and keeps the known heights exactly."""
    rows, cols = np.indices((300, 400))
    plane = 50.0 + 0.02 * cols - 0.01 * rows  # metres; the hole spans 2.2 m of it
    known = plane.copy()
    known[100:160, 150:230] = np.nan  # a hole
    known[:, 360:] = np.nan  # beyond the twin's edge
    for max_side, in_hole, beyond in ((1024, 1e-4, 1e-4), (128, 0.03, 0.06)):
        filled = filled_surface(known, max_side=max_side)
        have = np.isfinite(known)
        assert np.array_equal(filled[have], known[have]) and np.isfinite(filled).all()
        # exact on the pixels; a block's worth of slope (0.02 m a pixel) with 4 x 4 blocks
        assert np.max(np.abs(filled[100:160, 150:230] - plane[100:160, 150:230])) < in_hole
        assert np.max(np.abs(filled[:, 360:] - plane[:, 359:360])) < beyond  # the edge's heights, no slope


def test_the_default_gsd_is_the_views_pixel_footprint(filled):
    """views_gsd: the nadir views at about 12 m with f = 100 px give 0.12 m a pixel on the ground
    in reconstruction units, 0.24 m in the CRS (scale 2), to two figures."""
    _, _, _, _, rays, views = filled
    gsd = views_gsd(views, rays, TRANSFORM.scale)
    heights = [pose.centre[2] for pose in POSES]
    expected = 2.0 * np.median(heights) / PARAMS[0]
    assert gsd == pytest.approx(expected, rel=0.06), (gsd, expected)
    assert gsd == float(f"{gsd:.2g}")
