"""The projection engine against the CameraLight bake it stands beside: the same texels seen,
except within a pixel of an occlusion edge, and the same values within 0.002 C elsewhere."""

import numpy as np
import pytest
from conftest import ROOT

pytestmark = pytest.mark.blender


def _per_view(survey_path, engine, resolution, shard=None):
    import bpy

    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(survey_path).with_bake(resolution=resolution, engine=engine)
    bpy.ops.wm.read_homefile(use_empty=True)
    scene_data = survey_scene.build_scene(survey, shard, progress=None)
    views = {}
    result = bake_run.bake_survey(scene_data, on_view=lambda view, seen, idx, value, weight, cos: views.__setitem__(
        view.name, (seen.copy(), idx.copy(), value.astype(np.float64))))
    return scene_data, result, views


def _near_occlusion_edge(view, positions, rays):
    """Texels whose pixel lies within one pixel of an occlusion edge of this view: a depth
    discontinuity, or a crease where one part starts to hide another (a wall's edge over a window
    reveal seen edge-on: the depth is continuous there, the visible component changes)."""
    import cv2

    from thermal_twin.thermal_addon.bake.edge_weights import discontinuities, label_changes

    depth, labels = rays.depth_and_labels(view.camera, view.thermal_from_world)
    edge = discontinuities(depth) | label_changes(labels)
    near = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    xy = view.camera.img_from_cam(view.thermal_from_world.apply(positions))
    col = np.clip(np.nan_to_num(np.floor(xy[:, 0]), nan=-1), -1, view.camera.width).astype(int)
    row = np.clip(np.nan_to_num(np.floor(xy[:, 1]), nan=-1), -1, view.camera.height).astype(int)
    inside = (col >= 0) & (col < view.camera.width) & (row >= 0) & (row < view.camera.height)
    out = np.zeros(len(positions), bool)
    out[inside] = near[row[inside], col[inside]]
    return out


def _grazing(view, positions, normals, max_incidence_deg):
    to_cam = view.thermal_from_world.centre - positions
    cos = np.einsum("ij,ij->i", to_cam, normals) / np.linalg.norm(to_cam, axis=1)
    return cos < np.cos(np.radians(max_incidence_deg))


def _compare(survey_path, resolution, value_scale=1.0, shard=None):
    from thermal_twin.thermal_addon.bake.edge_weights import SceneRays
    from thermal_twin.thermal_addon.scene.mesh_arrays import triangle_components, world_triangles

    scene_a, a, views_a = _per_view(survey_path, "cameralight", resolution, shard)
    rays = SceneRays(*world_triangles(scene_a.target), labels=triangle_components(scene_a.target))
    _, b, views_b = _per_view(survey_path, "projection", resolution, shard)
    assert np.array_equal(a.covered, b.covered)
    assert all(r.engine == "projection" for r in b.views) and all(r.engine == "cameralight" for r in a.views)
    # The CameraLight bake's texels are Cycles' own sample points, the projection engine's the exact
    # points of the same barycentric layout (texel_raster.py): within float32 rounding, but on sliver
    # triangles Cycles' float32 barycentrics put a few texels up to 0.1 mm off. Those are not the
    # same surface point; the values are compared on the others.
    apart = np.abs(a.positions - b.positions).max(axis=1) > 8 * np.finfo(np.float32).eps * np.abs(a.positions).max()
    assert apart.mean() < 0.002, f"{apart.sum()} of {apart.size} texels apart"
    compared = 0
    for view, _ in scene_a.views:
        seen_a, idx_a, value_a = views_a[view.name]
        seen_b, idx_b, value_b = views_b[view.name]
        # seen beyond the incidence limit is rejected by both (a convex crease seen edge-on is lit by one
        # engine and not the other): compare what can be fused
        usable = ~_grazing(view, a.positions, a.normals, scene_a.survey.bake.max_incidence_deg)
        differ = (seen_a != seen_b) & usable
        if differ.any():
            edge = _near_occlusion_edge(view, a.positions[differ], rays)
            assert edge.all(), f"{view.name}: {int((~edge).sum())} texels seen by one engine only, away from edges"
        both, ia, ib = np.intersect1d(idx_a, idx_b, return_indices=True)
        same_point = ~apart[both]
        both, ia, ib = both[same_point], ia[same_point], ib[same_point]
        d = np.abs(value_a[ia] - value_b[ib]) * value_scale
        assert d.max() <= 0.002, f"{view.name}: values differ by up to {d.max():.4f} C"
        compared += both.size
    return compared


@pytest.mark.parametrize("variant", ["pinhole", "fisheye"])
def test_engines_agree_on_the_tiny_survey(addon, variant):
    assert _compare(ROOT / "sample_scenes" / "tiny" / variant / "survey.toml", 256) > 150000


def test_engines_agree_on_the_facade_views_above_the_balcony(addon):
    """Views 25..32 (raw counts, 0.01 C each) look down past the balcony slab onto the wall: occlusion."""
    from sample_scenes.facade import generate as facade

    compared = _compare(ROOT / "sample_scenes" / "facade" / "survey_known_line.toml", 512, facade.SLOPE,
                        slice(25, 33))
    assert compared > 200000


def test_the_bake_takes_the_depth_maps_the_scene_build_cast(addon, monkeypatch):
    """The projection engine takes each view's depth map from the scene build (cast there for the
    edge weights) when its occluders are the same triangles: the same samples, bit for bit, as
    casting them again; once another mesh takes part in the bake, it casts its own."""
    import bpy

    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.bake.edge_weights import SceneRays
    from thermal_twin.thermal_addon.scene.bake import bake_views
    from thermal_twin.thermal_addon.survey.schema import load_survey

    casts = []
    depth_map = SceneRays.depth_map
    monkeypatch.setattr(SceneRays, "depth_map", lambda self, *a, **k: casts.append(1) or depth_map(self, *a, **k))
    survey = load_survey(ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml").with_bake(
        resolution=256, engine="projection")
    bpy.ops.wm.read_homefile(use_empty=True)
    scene_data = survey_scene.build_scene(survey, progress=None)
    n = len(scene_data.views)
    depths = (scene_data.depths_digest, dict(scene_data.depths))
    assert len(depths[1]) == n > 4

    def bake(depths):
        out = {}
        bake_views(bpy.context.scene, scene_data.target, scene_data.views, survey.bake, depths=depths,
                   on_view=lambda view, seen, idx, value, weight, cos: out.__setitem__(
                       view.name, (seen.copy(), idx.copy(), value.astype(np.float64))))
        return out

    reused = bake(depths)
    assert not casts
    cast = bake(None)
    assert len(casts) == n
    for name, (seen, idx, value) in reused.items():
        assert np.array_equal(seen, cast[name][0]) and np.array_equal(idx, cast[name][1])
        assert np.array_equal(value, cast[name][2])
    bake_run.bake_survey(scene_data)  # takes them too, and lets them go
    assert len(casts) == n and scene_data.depths == {}
    bpy.ops.mesh.primitive_cube_add(size=0.01, location=(0.0, 0.0, -50.0))  # far below: changes no sample
    again = bake(depths)
    assert len(casts) == 2 * n and all(np.array_equal(again[k][1], cast[k][1]) for k in cast)


def test_engine_is_a_survey_setting_and_in_the_report(tmp_path):
    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.survey.schema import load_survey

    text = (ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml").read_text()
    survey = tmp_path / "survey.toml"
    for name in ("colmap/sparse/0", "mesh.obj", "thermal"):
        text = text.replace(f'"{name}"', f'"{(ROOT / "sample_scenes/tiny/pinhole" / name).as_posix()}"')
    survey.write_text(text + 'engine = "projection"\n')
    assert load_survey(survey).bake.engine == "projection"
    survey.write_text(text + 'engine = "raster"\n')
    with pytest.raises(InputError, match="engine must be one of cameralight, projection"):
        load_survey(survey)


@pytest.mark.parametrize("name", sorted(set(__import__("test_cameras").MODELS) - {"EQUIRECTANGULAR"}))
def test_the_camera_field_holds_every_point_that_lands_in_the_frame(name):
    """CameraField (the engine's culling) against the model itself: of a million directions in
    front of the camera, every one whose projection lands in the frame lies inside the field's
    angle and box, so culling never drops a texel the camera model would see."""
    from test_cameras import H, W, params_for

    from thermal_twin.thermal_addon.bake.projection import CameraField
    from thermal_twin.thermal_addon.camera.models import Camera

    camera = Camera(name, W, H, tuple(params_for(name)))
    field = CameraField.of(camera)
    rng = np.random.default_rng(7)
    d = rng.normal(size=(1_000_000, 3))
    d[:, 2] = np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    with np.errstate(all="ignore"):
        xy = camera.img_from_cam(d)
    lands = np.all(np.isfinite(xy), axis=1) & (xy[:, 0] >= 0) & (xy[:, 0] <= W) & (xy[:, 1] >= 0) & (xy[:, 1] <= H)
    assert lands.sum() > 1000
    angle = np.arctan2(np.hypot(d[:, 0], d[:, 1]), d[:, 2])
    assert angle[lands].max() <= field.angle
    assert field.angle < np.pi / 2 or field.box is None
    if field.box is not None:
        umin, umax, vmin, vmax = field.box
        u, v = d[lands, 0] / d[lands, 2], d[lands, 1] / d[lands, 2]
        assert u.min() >= umin and u.max() <= umax and v.min() >= vmin and v.max() <= vmax
        # and it is not the whole half-space: culling has something to cull
        assert angle[~lands].max() > field.angle


def test_tiles_in_the_field_hold_every_texel_in_the_frame(monkeypatch):
    """TexelTiles.rows_in_field against a brute force over every texel of the facade's atlas at
    256^2 and every view: no texel in the frame is left out, and most of the others are; the
    compiled runs and the numpy ones give the same rows."""
    from sample_scenes import kit
    from sample_scenes.facade import generate as facade
    from thermal_twin.thermal_addon.bake import projection
    from thermal_twin.thermal_addon.bake.projection import CameraField, TexelTiles

    res = 256
    charts = facade.charts()
    kit.pack_atlas(charts, 8, facade.TEXTURE)
    chart, _, _, points = kit.texel_positions(charts, res)
    covered = np.flatnonzero(chart.ravel() >= 0)
    positions = points.reshape(-1, 3)[covered]
    tiles = TexelTiles.of(covered, res, positions)
    camera = facade.THERMAL_CAMERA
    field = CameraField.of(camera)
    culled = []
    for _, rgb in facade.rgb_poses():
        pose = facade.THERMAL_FROM_RGB @ rgb
        xy = camera.img_from_cam(pose.apply(positions))
        lands = np.flatnonzero(np.all(np.isfinite(xy), axis=1) & (xy[:, 0] >= 0) & (xy[:, 0] <= camera.width)
                               & (xy[:, 1] >= 0) & (xy[:, 1] <= camera.height) & (pose.apply(positions)[:, 2] > 0))
        rows = tiles.rows_in_field(pose, field)
        with monkeypatch.context() as numpy_only:
            numpy_only.setattr(projection, "compiled_kernels", lambda: None)
            assert np.array_equal(tiles.rows_in_field(pose, field), rows)
        assert np.all(np.diff(rows) > 0)
        assert np.isin(lands, rows).all()
        culled.append(1 - len(rows) / len(positions))
    assert np.mean(culled) > 0.3


def test_the_scene_keeps_depth_maps_up_to_a_budget_and_the_bake_casts_the_rest(addon, monkeypatch):
    """A long flight's depth maps are not all held (survey_scene.DEPTHS_KEPT_BYTES): the scene keeps
    as many as fit, the bake casts the others itself, and every view's samples are the same."""
    import bpy

    from thermal_twin.thermal_addon.app import survey_scene
    from thermal_twin.thermal_addon.bake.edge_weights import SceneRays
    from thermal_twin.thermal_addon.scene.bake import bake_views
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml").with_bake(
        resolution=256, engine="projection")

    def bake(budget):
        monkeypatch.setattr(survey_scene, "DEPTHS_KEPT_BYTES", budget)
        bpy.ops.wm.read_homefile(use_empty=True)
        scene_data = survey_scene.build_scene(survey, progress=None)
        view = scene_data.views[0][0]
        kept = len(scene_data.depths)
        out, casts = {}, []
        depth_map = SceneRays.depth_map
        monkeypatch.setattr(SceneRays, "depth_map", lambda self, *a, **k: casts.append(1) or depth_map(self, *a, **k))
        bake_views(bpy.context.scene, scene_data.target, scene_data.views, survey.bake,
                   depths=(scene_data.depths_digest, scene_data.depths),
                   on_view=lambda view, seen, idx, value, weight, cos: out.__setitem__(
                       view.name, (idx.copy(), value.astype(np.float64))))
        monkeypatch.setattr(SceneRays, "depth_map", depth_map)
        return kept, len(casts), len(scene_data.views), view.camera.width * view.camera.height * 4, out

    kept_all, cast_all, n, one_map, every = bake(survey_scene.DEPTHS_KEPT_BYTES)
    kept, cast, _, _, some = bake(3 * one_map)
    assert (kept_all, cast_all) == (n, 0) and (kept, cast) == (3, n - 3) and n > 4
    for name, (idx, value) in every.items():
        assert np.array_equal(idx, some[name][0]) and np.array_equal(value, some[name][1])
