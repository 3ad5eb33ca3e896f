"""thermal ortho: the tiny survey (a 1 m cube on a 4 m ground plate) georeferenced into UTM by a known
similarity (large coordinates, tilted), baked, and mosaicked straight down. The mosaic is checked
against the twin's own texels at each pixel's ground point (found with the scene's analytic
geometry, not the mosaic's ray caster), and the flat ground against an independent projection of
the thermal images through pycolmap's camera model."""

import contextlib
import io
import json

import cv2
import numpy as np
import pytest
import rasterio
import rasterio.transform
import trimesh
from conftest import ROOT, tiny_survey_copy
from test_georeference import TRUTH

from thermal_twin.thermal_addon.app.cli import main
from thermal_twin.thermal_addon.app.profile_run import closest_on_triangles
from thermal_twin.thermal_addon.io import outputs  # noqa: F401  (lets OpenCV read EXR)

TINY = ROOT / "sample_scenes" / "tiny" / "pinhole"
GSD = 0.02
CUBE = (np.array([-0.5, -0.5, 0.0]), np.array([0.5, 0.5, 1.0]))  # sample_scenes/tiny/generate.py


def _slab(origin, direction, lo, hi):
    """(t_near, t_far) of a ray against the box, t_near > t_far when it misses (Kay and Kajiya)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - origin) / direction, (hi - origin) / direction
    return np.max(np.minimum(t1, t2), axis=-1), np.min(np.maximum(t1, t2), axis=-1)


def _cli(args):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(args + ["--json"])
    return code, (json.loads(buf.getvalue()) if code == 0 else None)


@pytest.fixture(scope="module")
def ortho(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ortho")
    tiny_survey_copy(tmp, f'\n[georeference]\ncrs = "EPSG:32633"\ntransform = {TRUTH.matrix().tolist()}\n')
    assert main(["bake", str(tmp / "survey.toml"), "--out", str(tmp / "twin"), "--engine", "projection"]) == 0
    code, summary = _cli(["ortho", str(tmp / "twin"), "--gsd", str(GSD), "--out", str(tmp / "mosaic" / "ortho.tif")])
    assert code == 0
    return tmp, summary


def _obj(path):
    """v, vt and f (v/vt) of a triangle OBJ, read line by line: (vertices, faces (n, 3, 2), uv)."""
    v, vt, f = [], [], []
    for line in path.read_text().splitlines():
        kind, *rest = line.split() or [""]
        if kind == "v":
            v.append([float(x) for x in rest[:3]])
        elif kind == "vt":
            vt.append([float(x) for x in rest[:2]])
        elif kind == "f":
            f.append([[int(i) - 1 for i in corner.split("/")[:2]] for corner in rest])
    return np.array(v), np.array(f), np.array(vt)


def _ground_points(ds, rows, cols):
    """Each pixel centre's first surface straight down, in the reconstruction frame (float64), from
    the analytic scene: the cube's box, else the ground plate z = 0."""
    e, n = rasterio.transform.xy(ds.transform, rows, cols, offset="center")
    world = np.column_stack([e, n, np.full(len(rows), 1000.0)])
    origin = (world - TRUTH.translation) @ TRUTH.rotation / TRUTH.scale  # R^T (w - t) / s, row-wise
    down = TRUTH.rotation.T @ [0.0, 0.0, -1.0]
    near, far = _slab(origin, down, *CUBE)
    on_cube = (near <= far) & (far > 0)
    t = np.where(on_cube, near, -origin[:, 2] / down[2])
    return origin + t[:, None] * down, on_cube


@pytest.mark.blender
def test_the_mosaic_is_the_twin_in_the_crs(ortho):
    tmp, summary = ortho
    twin = tmp / "twin"
    with rasterio.open(tmp / "mosaic" / "ortho.tif") as ds:
        assert ds.crs.to_epsg() == 32633 and ds.count == 3 and ds.dtypes == ("float32",) * 3
        assert np.isnan(ds.nodata) and ds.descriptions == ("temperature_C", "views", "source")
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert ds.res == (GSD, GSD) and ds.transform.b == 0 and ds.transform.d == 0  # north up
        # the default bounds hold the whole twin: every corner of the ground plate
        corners = TRUTH.apply(np.array([[x, y, 0.0] for x in (-2, 2) for y in (-2, 2)]))
        b = ds.bounds
        assert np.all((corners[:, 0] > b.left) & (corners[:, 0] < b.right))
        assert np.all((corners[:, 1] > b.bottom) & (corners[:, 1] < b.top))
        temp, views, source = ds.read(1), ds.read(2), ds.read(3)
    # every pixel over the plate's inner 3 m x 3 m has a temperature (the views all see it)
    with rasterio.open(tmp / "mosaic" / "ortho.tif") as ds:
        all_rows, all_cols = np.indices(temp.shape).reshape(2, -1)
        ground, _ = _ground_points(ds, all_rows, all_cols)
    inner = np.max(np.abs(ground[:, :2]), axis=1) < 1.5
    assert inner.sum() > 20000 and np.isfinite(temp.ravel()[inner]).all()
    # the twin's own pixels (source 0); past the plate's rim the views fill in what they saw there
    # (test_ortho_fill.py checks those)
    rows, cols = np.nonzero(source == 0)
    pick = np.random.default_rng(3).choice(len(rows), 2000, replace=False)
    rows, cols = rows[pick], cols[pick]
    with rasterio.open(tmp / "mosaic" / "ortho.tif") as ds:
        local, on_cube = _ground_points(ds, rows, cols)
    # the texel under each point: the UV of the closest point of the twin's mesh (a brute-force
    # query over all triangles, not a ray)
    vertices, faces, uv_of = _obj(twin / "mesh.obj")
    found = [closest_on_triangles(vertices, faces[:, :, 0], p) for p in local]
    closest, tri = np.array([f[0] for f in found]), np.array([f[1] for f in found])
    assert np.max(np.linalg.norm(closest - local, axis=1)) < 1e-6
    # pixels within 2 mm of a cube edge can fall on either side of it: leave them out
    inside = np.min(np.abs(np.abs(local[:, :2]) - 0.5), axis=1) > 0.002
    bary = trimesh.triangles.points_to_barycentric(vertices[faces[tri, :, 0]], closest)
    uv = np.einsum("kj,kjc->kc", bary, uv_of[faces[tri, :, 1]])
    texture = outputs.read_exr(twin / "temperature.exr")
    count = outputs.read_exr(twin / "views.exr")
    h, w = texture.shape
    r = np.clip(np.floor(uv[:, 1] * h), 0, h - 1).astype(int)
    c = np.clip(np.floor(uv[:, 0] * w), 0, w - 1).astype(int)
    own = inside & np.isfinite(texture[r, c])
    assert np.array_equal(temp[rows, cols][own], texture[r, c][own])
    assert np.array_equal(views[rows, cols][own], count[r, c][own])
    # the views band's nodata (NaN, the file's one nodata) is true: exactly where no temperature is
    assert np.array_equal(np.isnan(views), np.isnan(temp)) and np.all(views[np.isfinite(views)] >= 1)
    # texels along a chart's edge whose centre is off the chart hold nothing: their nearest seen
    # neighbour stands in
    edge = inside & ~own
    for k in np.flatnonzero(edge):
        around = texture[max(r[k] - 1, 0):r[k] + 2, max(c[k] - 1, 0):c[k] + 2]
        assert np.isfinite(temp[rows[k], cols[k]]) and temp[rows[k], cols[k]] in around
    assert on_cube[inside].sum() > 100 and (~on_cube[inside]).sum() > 1000  # both surfaces were checked
    assert summary["crs"] == "EPSG:32633" and summary["local_offset"] == [512000.0, 5401000.0, 0.0]
    png = cv2.imread(str(tmp / "mosaic" / "ortho.png"), cv2.IMREAD_UNCHANGED)
    assert png.shape == temp.shape + (4,) and np.array_equal(png[..., 3] > 0, np.isfinite(temp))
    world_file = [float(v) for v in (tmp / "mosaic" / "ortho.pgw").read_text().split()]
    assert world_file[0] == pytest.approx(GSD) and world_file[4] == pytest.approx(b.left + GSD / 2)


@pytest.mark.blender
def test_flat_ground_matches_an_independent_projection(ortho):
    """Ground pixels against the mean of the thermal images at the ground point, projected with
    pycolmap's cameras, occlusion by the cube from its box: within 0.05 C."""
    import pycolmap

    tmp, _ = ortho
    with rasterio.open(tmp / "mosaic" / "ortho.tif") as ds:
        temp = ds.read(1)
        rows, cols = np.nonzero(ds.read(3) == 0)  # the twin's texels
        pick = np.random.default_rng(5).choice(len(rows), 1500, replace=False)
        rows, cols = rows[pick], cols[pick]
        local, on_cube = _ground_points(ds, rows, cols)
    # away from the cube's foot (the bake's texels there straddle two surfaces) and the plate's rim
    # (a bilinear sample of an image there mixes in the sky behind the rim; a footprint at grazing
    # incidence is long)
    keep = ~on_cube & (np.max(np.abs(local[:, :2]), axis=1) < 1.8) & (np.max(np.abs(local[:, :2]), axis=1) > 0.55)
    rows, cols, local = rows[keep], cols[keep], local[keep]
    rec = pycolmap.Reconstruction(str(TINY / "colmap" / "sparse" / "0"))
    total, weight = np.zeros(len(local)), np.zeros(len(local))
    for image in rec.images.values():
        pose = image.cam_from_world() if callable(image.cam_from_world) else image.cam_from_world
        camera = rec.cameras[image.camera_id]
        cam = local @ pose.rotation.matrix().T + pose.translation
        xy = np.asarray(camera.img_from_cam(cam))
        centre = -pose.rotation.matrix().T @ pose.translation
        # the box grown by two pixels' footprint (2.5 cm at 3.5 m): a bilinear sample next to the
        # cube's silhouette mixes it in (the bake's edge weights leave those pixels out)
        near, far = _slab(np.broadcast_to(centre, local.shape), local - centre, CUBE[0] - 0.05, CUBE[1] + 0.05)
        hidden = (near <= far) & (far > 0) & (near < 1)
        ok = (cam[:, 2] > 0) & ~hidden & (xy[:, 0] > 2) & (xy[:, 1] > 2) & (xy[:, 0] < camera.width - 2) & (
            xy[:, 1] < camera.height - 2)
        img = cv2.imread(str(TINY / "thermal" / (image.name.rsplit(".", 1)[0] + ".exr")), cv2.IMREAD_UNCHANGED)
        # COLMAP pixel centres are at +0.5: remap's are at integers
        value = cv2.remap(img, (xy[:, 0] - 0.5).astype(np.float32)[None], (xy[:, 1] - 0.5).astype(np.float32)[None],
                          cv2.INTER_LINEAR)[0]
        total += np.where(ok, value, 0.0)
        weight += ok
    seen = weight > 0
    assert seen.mean() > 0.95
    error = temp[rows, cols][seen] - total[seen] / weight[seen]
    assert np.max(np.abs(error)) < 0.05, np.max(np.abs(error))  # here: 1099 pixels, max 0.033 C, RMSE 0.007 C


@pytest.mark.blender
def test_bad_ortho_requests_are_named(ortho, tmp_path, capsys):
    tmp, _ = ortho
    twin = str(tmp / "twin")
    assert _cli(["ortho", twin, "--gsd", "0", "--out", str(tmp_path / "o.tif")])[0] == 2
    assert "--gsd" in capsys.readouterr().err
    assert _cli(["ortho", twin, "--gsd", "0.1", "--out", str(tmp_path / "o.png")])[0] == 2
    assert "must end in .tif" in capsys.readouterr().err
    assert _cli(["ortho", twin, "--gsd", "0.1", "--bounds", "0,0,10,10", "--out", str(tmp_path / "o.tif")])[0] == 2
    assert "no pixel" in capsys.readouterr().err
    assert _cli(["ortho", twin, "--gsd", "0.00001", "--out", str(tmp_path / "o.tif")])[0] == 2
    assert "too large" in capsys.readouterr().err
    report = json.loads((tmp / "twin" / "report.json").read_text())
    plain = tmp_path / "plain"
    plain.mkdir()
    for f in (tmp / "twin").iterdir():
        if f.is_file():
            (plain / f.name).write_bytes(f.read_bytes())
    del report["georeference"]
    (plain / "report.json").write_text(json.dumps(report))
    assert _cli(["ortho", str(plain), "--gsd", "0.1", "--out", str(tmp_path / "o.tif")])[0] == 2
    err = capsys.readouterr().err
    assert "not georeferenced" in err and "report.json" in err
    assert not list(tmp_path.glob("o*"))  # nothing half written


@pytest.mark.blender
def test_the_real_dji_flight_from_gps_alone(tmp_path):
    """The real M2EA survey georeferenced from its images' GPS (no GCP): the camera centres fit
    within the drone's GPS accuracy, and the mosaic is in the right UTM zone, holds every view's
    ground footprint and has a value almost everywhere inside them."""
    import pycolmap
    from conftest import dataset
    from shapely.geometry import Polygon

    from thermal_twin.thermal_addon.geo.reconstruct import terrain_from_model

    sparse = dataset("dji_m2ea_nadir", "colmap_sparse")
    terrain_from_model(sparse, tmp_path / "terrain.obj")
    survey = tmp_path / "survey.toml"
    survey.write_text(f"""name = "real flight"
[reconstruction]
colmap = "{sparse}"
mesh = "terrain.obj"
[thermal]
images = "{dataset("dji_m2ea_nadir", "images")}"
pairing = "colmap"
format = "dji_rjpeg"
values = "celsius"
[bake]
resolution = 256
fusion = "median"
max_incidence_deg = 70
edge_margin_px = 2
[georeference]
crs = "auto-utm"
gps = "exif"
""")
    code, geo = _cli(["georeference", str(survey)])
    assert code == 0 and geo["crs"] == "EPSG:32649"  # 113.33 deg E, 23.06 deg N: UTM zone 49 north
    # horizontal GNSS accuracy of the Mavic 2 Enterprise Advanced: +-1.5 m (here 0.77 m RMS, 3D)
    assert geo["rms_m"] < 1.5 and len(geo["residuals"]) == 33 and geo["warnings"] == []
    lag = geo["gps_along_track"]  # without it: 2.79 m RMS, +-3 m alternating with the legs
    assert lag["rms_without_m"] > 2 * geo["rms_m"] and 1.0 < lag["offset_m"] < 5.0
    assert main(["bake", str(survey), "--out", str(tmp_path / "twin"), "--engine", "projection"]) == 0
    code, summary = _cli(["ortho", str(tmp_path / "twin"), "--gsd", "0.5", "--out", str(tmp_path / "ortho.tif")])
    assert code == 0 and summary["coverage"] > 0.3
    with rasterio.open(tmp_path / "ortho.tif") as ds:
        assert ds.crs.to_epsg() == 32649
        b, temp = ds.bounds, ds.read(1)
    assert 0.0 < np.nanmedian(temp) < 30.0  # a January afternoon in Guangzhou, degrees C
    # every view's footprint: its image corners through pycolmap's camera onto the ground plane
    # (the terrain's median height in the CRS)
    from thermal_twin.thermal_addon.geo.georeference import Similarity

    transform = Similarity.from_matrix(geo["matrix"])
    vertices = _obj(tmp_path / "twin" / "mesh.obj")[0]
    ground = np.median(transform.apply(vertices)[:, 2])
    rec = pycolmap.Reconstruction(str(sparse))
    polygons = []
    for image in rec.images.values():
        pose = image.cam_from_world()
        camera = rec.cameras[image.camera_id]
        corners = np.array([[0, 0], [camera.width, 0], [camera.width, camera.height], [0, camera.height]], float)
        rays = np.column_stack([camera.cam_from_img(corners), np.ones(4)]) @ pose.rotation.matrix()
        origin = transform.apply((-pose.rotation.matrix().T @ pose.translation)[None])[0]
        rays = rays @ transform.rotation.T
        feet = origin[:2] + ((ground - origin[2]) / rays[:, 2])[:, None] * rays[:, :2]
        assert np.all((feet[:, 0] >= b.left) & (feet[:, 0] <= b.right)), image.name
        assert np.all((feet[:, 1] >= b.bottom) & (feet[:, 1] <= b.top)), image.name
        polygons.append(Polygon(feet))
    # issue #34's acceptance: at least 95 % of the pixels inside the union of the footprints (on
    # the plane at the median height) have a value; here 96.9 % (the twin alone: 53.1 %)
    import shapely
    from shapely.ops import unary_union

    with rasterio.open(tmp_path / "ortho.tif") as ds:
        source = ds.read(3)
        rows, cols = np.indices(temp.shape).reshape(2, -1)
        e, n = rasterio.transform.xy(ds.transform, rows, cols, offset="center")
    inside = shapely.contains_xy(unary_union(polygons), np.asarray(e), np.asarray(n)).reshape(temp.shape)
    assert np.isfinite(temp[inside]).mean() >= 0.95 and 0.3 < np.mean(source[inside] == 0) < 0.8


@pytest.mark.blender
def test_blender_writes_the_mosaic_of_a_placed_twin(ortho, blender, tmp_path):
    """The saved .blend of a georeferenced bake opens placed in its CRS: Write Thermal Orthomosaic
    makes the same mosaic as `thermal ortho` on the folder, the pixels the twin has no texel for
    filled from the projectors' images (each less the offset its bake removed) as thermal ortho
    fills them from the survey's files; the tools that compute in the reconstruction frame refuse
    the placed scene until it is taken back."""
    import bpy

    tmp, _ = ortho
    bpy.ops.wm.open_mainfile(filepath=str(tmp / "twin" / "thermal_twin.blend"))
    scene = bpy.context.scene
    twin = next(o for o in scene.objects if o.type == "MESH" and o.data.uv_layers and o.parent is not None)
    bpy.context.view_layer.objects.active = twin
    assert not bpy.ops.thermal.bake_texture.poll() and not bpy.ops.thermal.import_mesh.poll()
    assert bpy.ops.thermal.write_ortho.poll()
    assert scene.thermal.ortho_gsd_auto  # the default: the views' own, as thermal ortho without --gsd
    scene.thermal.ortho_gsd_auto, scene.thermal.ortho_gsd = False, GSD
    out = tmp_path / "blender_ortho.tif"
    assert bpy.ops.thermal.write_ortho(filepath=str(out)) == {"FINISHED"}
    with rasterio.open(out) as a, rasterio.open(tmp / "mosaic" / "ortho.tif") as b:
        assert a.crs == b.crs and a.res == b.res
        # both span the twin and the views' footprints: the same whole-gsd lattice, the bounds
        # within a pixel (the scene's float32 projector poses against the survey's float64)
        col0 = round((a.bounds.left - b.bounds.left) / GSD)
        row0 = round((b.bounds.top - a.bounds.top) / GSD)
        assert abs(col0) <= 1 and abs(row0) <= 1 and abs(a.width - b.width) <= 2 and abs(a.height - b.height) <= 2
        mine, theirs = np.full((b.height, b.width, 2), np.nan, np.float32), np.dstack([b.read(1), b.read(3)])
        rows = slice(max(row0, 0), min(row0 + a.height, b.height))
        cols = slice(max(col0, 0), min(col0 + a.width, b.width))
        mine[rows, cols] = np.dstack([a.read(1), a.read(3)])[rows.start - row0:rows.stop - row0,
                                                               cols.start - col0:cols.stop - col0]
    filled = theirs[..., 1] >= 1
    assert filled.sum() > 100  # the tiny survey's views reach past its ground plate
    for part in (~filled & np.isfinite(theirs[..., 0]), filled):  # the twin's texels, then the views'
        both = part & np.isfinite(mine[..., 0])
        # float32 Blender coordinates (a few metres from the offset) against float64: a pixel centre
        # within 1e-4 m of a texel edge may pick the neighbour texel, a view's sample its neighbour
        assert both.sum() > 0.99 * part.sum()
        assert np.mean(mine[both, 1] == theirs[both, 1]) > 0.99  # the same source: the twin, or the same view
        close = np.abs(mine[both, 0] - theirs[both, 0]) < 1e-3
        assert close.mean() > 0.99, close.mean()
    assert bpy.ops.thermal.back_to_reconstruction() == {"FINISHED"}
    assert bpy.ops.thermal.import_mesh.poll()


CORNER = [f"DJI_202501171114{s}_{n:04d}_T" for s, n in (("24", 165), ("27", 167), ("31", 169), ("34", 171),
                                                        ("36", 173), ("39", 175), ("41", 177))]


@pytest.mark.blender
def test_the_mosaic_is_as_complete_as_the_flight(tmp_path, blender):
    """A crop of the real M2EA flight (the 7 frames around its turn, where the views reach past
    the terrain that the sparse points make): at least 95 % of the pixels inside the union of
    the views' ground footprints (the image corners through pycolmap onto the ground, united by
    shapely) have a value, from the twin where it has a texel, else from a view (band 3 says
    which); the default GSD is the views' own; the PNG is coloured from the 2nd to the 98th
    percentile of the mosaic."""
    import os

    import pycolmap
    import shapely
    from conftest import dataset, real_survey
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    from thermal_twin.thermal_addon.geo.georeference import Similarity
    from thermal_twin.thermal_addon.io.colormaps import DEFAULT, false_colour

    images = dataset("dji_m2ea_nadir", "images")
    # the georeference of the whole flight (its GPS; 7 frames alone cannot fix the rotation)
    whole = tmp_path / "whole"
    whole.mkdir()
    survey = real_survey(whole, "resolution = 256")
    survey.write_text(survey.read_text() + '[georeference]\ncrs = "auto-utm"\ngps = "exif"\n')
    code, geo = _cli(["georeference", str(survey)])
    assert code == 0 and geo["crs"] == "EPSG:32649"
    crop = tmp_path / "crop"
    (crop / "images").mkdir(parents=True)
    for name in CORNER:
        os.symlink(images / f"{name}.JPG", crop / "images" / f"{name}.JPG")
    survey = real_survey(crop, 'resolution = 256\nfusion = "median"\nengine = "projection"', images="images")
    text = survey.read_text().replace('values = "celsius"\n', 'values = "celsius"\nharmonise = "shading"\n')
    survey.write_text(text + f'[georeference]\ncrs = "EPSG:32649"\ntransform = {geo["matrix"]}\n')
    assert main(["bake", str(survey), "--out", str(crop / "twin")]) == 0
    code, summary = _cli(["ortho", str(crop / "twin"), "--out", str(crop / "ortho.tif")])
    assert code == 0
    transform = Similarity.from_matrix(geo["matrix"])
    # the default GSD: the flight's height over the focal length (about 120 m / 690 px), in metres
    rec = pycolmap.Reconstruction(str(dataset("dji_m2ea_nadir", "colmap_sparse")))
    vertices = _obj(crop / "twin" / "mesh.obj")[0]
    ground = np.median(transform.apply(vertices)[:, 2])
    mine = [im for im in rec.images.values() if im.name.rsplit(".", 1)[0] in CORNER]
    assert len(mine) == 7
    heights = [transform.apply(im.cam_from_world().inverse().translation[None])[0, 2] - ground for im in mine]
    focal = rec.cameras[mine[0].camera_id].mean_focal_length()
    assert summary["gsd"] == pytest.approx(np.median(heights) / focal, rel=0.1), (summary["gsd"], heights, focal)
    # each view's footprint on the surface it sees: the rays through its frame's border (pycolmap's
    # model) to the twin's mesh (trimesh, in the reconstruction frame), or where they miss it to
    # the plane at the terrain's median height. (On the plane alone, a footprint's edge over
    # ground higher than the median reaches past what the view sees: there 93.9 % are valued.)
    mesh = trimesh.Trimesh(vertices, _obj(crop / "twin" / "mesh.obj")[1][:, :, 0], process=False)
    polygons = []
    for image in mine:
        pose = image.cam_from_world()
        camera = rec.cameras[image.camera_id]
        w, h = camera.width, camera.height
        t = np.linspace(0.0, 1.0, 33)[:-1]
        border = np.concatenate([np.column_stack([t * w, 0 * t]), np.column_stack([w + 0 * t, t * h]),
                                 np.column_stack([(1 - t) * w, h + 0 * t]), np.column_stack([0 * t, (1 - t) * h])])
        rays = np.column_stack([camera.cam_from_img(border), np.ones(len(border))]) @ pose.rotation.matrix()
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        centre = -pose.rotation.matrix().T @ pose.translation
        origin = transform.apply(centre[None])[0]
        world_rays = rays @ transform.rotation.T
        feet = origin[:2] + ((ground - origin[2]) / world_rays[:, 2])[:, None] * world_rays[:, :2]
        locations, ray, _ = mesh.ray.intersects_location(np.broadcast_to(centre, rays.shape), rays,
                                                         multiple_hits=False)
        feet[ray] = transform.apply(locations)[:, :2]
        polygons.append(Polygon(feet).buffer(0))
    footprints = unary_union(polygons)
    with rasterio.open(crop / "ortho.tif") as ds:
        assert ds.count == 3 and ds.descriptions == ("temperature_C", "views", "source")
        temp, views, source = ds.read(1), ds.read(2), ds.read(3)
        names = json.loads(ds.tags()["source_views"])
        rows, cols = np.indices(temp.shape).reshape(2, -1)
        e, n = rasterio.transform.xy(ds.transform, rows, cols, offset="center")
    inside = shapely.contains_xy(footprints, np.asarray(e), np.asarray(n)).reshape(temp.shape)
    valued = np.isfinite(temp[inside]).mean()
    twin = source[inside] == 0
    # here: 98.2 % valued, 55.6 % from the twin (what the mosaic had before the views filled it)
    assert inside.sum() > 100000 and valued >= 0.95, valued
    assert 0.2 < twin.mean() < 0.8  # both sources took part
    assert sorted(names) == sorted(CORNER)
    from_views = source >= 1
    assert np.all(views[from_views] == 1) and set(np.unique(source[from_views])) <= set(range(1, 8))
    assert np.array_equal(np.isnan(source), np.isnan(temp)) and np.array_equal(np.isnan(views), np.isnan(temp))
    # the twin's pixels and the views' agree in level where they meet (pixel pairs side by side;
    # here 2,286 pairs, median step -0.11 C): the fill takes each view's harmonisation offset and
    # shading off, as the twin's fusion did
    left, right = source[:, :-1], source[:, 1:]
    step = np.concatenate([(temp[:, 1:] - temp[:, :-1])[(left == 0) & (right >= 1)],
                           (temp[:, :-1] - temp[:, 1:])[(right == 0) & (left >= 1)]])
    assert len(step) > 500 and abs(np.median(step)) < 0.2, (len(step), np.median(step))
    seen = np.isfinite(temp)
    lo, hi = np.percentile(temp[seen], [2, 98])
    assert summary["colour_range_2_98"] == pytest.approx([lo, hi], abs=1e-4)
    png = cv2.imread(str(crop / "ortho.png"), cv2.IMREAD_UNCHANGED)
    expected = np.rint(false_colour(temp, lo, hi, DEFAULT)[..., ::-1] * 255)
    assert np.max(np.abs(png[..., :3][seen].astype(float) - expected[seen])) <= 1
    assert (crop / "ortho_legend.png").is_file()
    # Blender's Write Thermal Orthomosaic on the twin's .blend (placed in its CRS, the views' own
    # GSD): the same mosaic, the holes filled from the projectors' images less each one's offset
    # and shading (kept on the projectors by the bake) as thermal ortho fills them from the files
    blender.ops.wm.open_mainfile(filepath=str(crop / "twin" / "thermal_twin.blend"))
    scene = blender.context.scene
    blender.context.view_layer.objects.active = next(o for o in scene.objects if o.type == "MESH"
                                                     and o.data.uv_layers and o.parent is not None)
    shading = [list(o.data.thermal.shading) for o in scene.objects if o.type == "LIGHT" and o.data.thermal.is_projector]
    assert len(shading) == 7 and all(any(c) for c in shading)
    assert blender.ops.thermal.write_ortho(filepath=str(crop / "blender.tif")) == {"FINISHED"}
    with rasterio.open(crop / "blender.tif") as ds:
        assert ds.res == (summary["gsd"], summary["gsd"]) and ds.shape == temp.shape
        assert max(abs(a - b) for a, b in zip(ds.bounds, summary["bounds"])) < summary["gsd"]
        theirs, their_source = ds.read(1), ds.read(3)
    for part in (source == 0, source >= 1):  # the twin's texels, then the views'
        both = part & np.isfinite(theirs) & (their_source == source)
        assert both.sum() > 0.99 * part.sum(), both.sum() / part.sum()
        # float32 Blender poses: a pixel on an edge may take its neighbour's texel or view sample
        # (measured: the views' pixels within 0.0016 C, all of them; of the twin's 99.998 %)
        close = np.abs(theirs[both] - temp[both]) < 0.01
        assert close.mean() > 0.99, close.mean()


@pytest.mark.blender
def test_the_scene_mosaic_reads_each_view_in_the_twins_units(blender, tmp_path):
    """What the scene's mosaic fills from: a projector's own values (kept in its image's alpha
    beside what its light projects, through a save and reopen), and the line from them to the
    twin's texture, composed with the Calibration panel's fit; a bake from before the scene kept
    the line fills nothing (view_line says why) rather than mixing units."""
    import bpy

    from thermal_twin.thermal_addon.scene.bake_result import (
        BAKED_IMAGE,
        CELSIUS_IMAGE,
        LINE_PROPERTY,
        view_line,
    )
    from thermal_twin.thermal_addon.scene.projectors import VALUE_IN_ALPHA, projector_values, thermal_image
    from thermal_twin.thermal_addon.scene.review import float_image

    rng = np.random.default_rng(7)
    values = rng.uniform(-30.0, 60.0, (48, 64)).astype(np.float32)
    values[rng.random(values.shape) < 0.1] = np.nan  # no sensor data there
    weights = np.where(rng.random(values.shape) < 0.3, 0.0, rng.uniform(0.05, 1.0, values.shape)).astype(np.float32)
    light = bpy.data.lights.new("p", "SPOT")
    light.use_nodes = True
    node = light.node_tree.nodes.new("ShaderNodeTexImage")
    node.name = "Thermal Image"
    node.image = thermal_image("Thermal view", values, weights)
    node.image.pack()
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Projector", light))
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    proj = bpy.data.objects["Projector"]
    got = projector_values(proj)
    # every value the sensor has, the weight-0 pixels too (R = value x weight lost them)
    assert np.array_equal(np.isnan(got), np.isnan(values))
    assert np.array_equal(got[np.isfinite(got)], values[np.isfinite(values)].astype(np.float64))
    del proj.data.node_tree.nodes["Thermal Image"].image[VALUE_IN_ALPHA]  # an image made before: R / G
    old = projector_values(proj)
    kept = np.isfinite(values) & (weights > 0)
    assert np.array_equal(np.isfinite(old), kept)
    assert np.allclose(old[kept], values[kept], rtol=1e-6, atol=0)

    scene = bpy.context.scene
    baked = float_image(BAKED_IMAGE, np.zeros((4, 4), np.float32))
    assert view_line(scene, baked)[0] is None and "bake it again" in view_line(scene, baked)[1]
    baked[LINE_PROPERTY] = [0.04, -273.15]  # a known line, raw counts to C
    assert view_line(scene, baked) == ((pytest.approx(0.04), pytest.approx(-273.15)), False)
    celsius = float_image(CELSIUS_IMAGE, np.zeros((4, 4), np.float32))
    assert view_line(scene, celsius)[0] is None  # the panel's fit is gone
    scene.thermal.has_fit, scene.thermal.slope, scene.thermal.intercept = True, 1.1, -0.5
    (slope, intercept), _ = view_line(scene, celsius)
    raw = rng.uniform(6000, 9000, 5)
    assert np.allclose(slope * raw + intercept, 1.1 * (0.04 * raw - 273.15) - 0.5, rtol=1e-6)
