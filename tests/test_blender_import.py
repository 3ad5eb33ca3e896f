"""COLMAP and mesh import into Blender, checked against pycolmap on the real castle model."""

import shutil

import numpy as np
import pycolmap
import pytest
from conftest import dataset

pytestmark = pytest.mark.blender

CASTLE = ("colmap_sceaux_castle",)


def _blender_projection(bpy, scene, obj, xyz):
    """Pixels of world points through the Blender camera, then the kept distortion."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from thermal_twin.thermal_addon.scene.camera_objects import activate_camera

    activate_camera(scene, obj)
    camera = obj.data.thermal.to_camera()
    w, h = scene.render.resolution_x, scene.render.resolution_y
    ndc = np.array([tuple(world_to_camera_view(scene, obj, Vector(p))) for p in xyz])
    pinhole = np.column_stack([ndc[:, 0] * w, (1.0 - ndc[:, 1]) * h])
    fx, fy = camera.focal
    cx, cy = camera.principal_point
    normalized = np.column_stack([(pinhole[:, 0] - cx) / fx, (pinhole[:, 1] - cy) / fy])
    return camera.img_from_normalized(normalized)


@pytest.mark.parametrize("variant", ["bin", "txt", "not_shared_txt"])
def test_castle_reprojection_through_blender_cameras(blender, variant):
    from thermal_twin.thermal_addon.scene.colmap_import import import_colmap

    path = dataset(*CASTLE, variant)
    result = import_colmap(path)
    ref = pycolmap.Reconstruction(str(path))
    assert len(result.cameras) == 11
    scene = blender.context.scene
    distances, worst = [], 0.0
    for obj in result.cameras:
        image = ref.images[obj.data.thermal.image_id]
        ids = [p.point3D_id for p in image.points2D if p.has_point3D()]
        xy_obs = np.array([p.xy for p in image.points2D if p.has_point3D()])
        xyz = np.array([ref.points3D[i].xyz for i in ids])
        ours = _blender_projection(blender, scene, obj, xyz)
        theirs = np.array(ref.cameras[image.camera_id].img_from_cam(
            (xyz @ image.cam_from_world().rotation.matrix().T) + image.cam_from_world().translation))
        worst = max(worst, float(np.max(np.abs(ours - theirs))))
        distances.append(np.linalg.norm(ours - xy_obs, axis=1))
    assert worst <= 0.01
    # COLMAP's mean reprojection error is the mean over points of the per-point mean; rebuild it.
    per_obs = np.concatenate(distances)
    assert np.mean(per_obs) == pytest.approx(_mean_observation_error(ref), rel=0.01)


def _mean_observation_error(ref):
    total, n = 0.0, 0
    for image in ref.images.values():
        cam = ref.cameras[image.camera_id]
        for p in image.points2D:
            if p.has_point3D():
                xy = cam.img_from_cam(image.cam_from_world() * ref.points3D[p.point3D_id].xyz)
                total += float(np.linalg.norm(np.asarray(xy) - p.xy))
                n += 1
    return total / n


def test_bin_and_txt_build_the_same_scene(blender):
    from thermal_twin.thermal_addon.scene.colmap_import import import_colmap

    def scene_of(variant):
        blender.ops.wm.read_homefile(use_empty=True)
        cams = import_colmap(dataset(*CASTLE, variant)).cameras
        return {o.name: (np.array(o.matrix_world), o.data.lens, o.data.shift_x, o.data.shift_y) for o in cams}

    b, t = scene_of("bin"), scene_of("txt")
    assert b.keys() == t.keys()
    for name in b:
        # the dataset's text files carry 6 significant digits, float32 matrices 7
        assert np.allclose(b[name][0], t[name][0], atol=2e-5)
        assert b[name][1] == pytest.approx(t[name][1], rel=1e-5)
        assert b[name][2] == pytest.approx(t[name][2], abs=1e-6)


def test_import_builds_collections_points_and_camera_models(blender):
    from thermal_twin.thermal_addon.scene.colmap_import import import_colmap

    result = import_colmap(dataset(*CASTLE, "bin"))
    recon = blender.data.collections["Reconstruction"]
    assert {c.name for c in recon.children} == {"Cameras", "Points"}
    assert len(blender.data.collections["Cameras"].objects) == 11
    pts = result.points
    assert len(pts.data.vertices) == 7862
    assert pts.data.color_attributes["point_color"].domain == "POINT"
    assert pts.modifiers["Points"].node_group.name == "Thermal Point Cloud"
    model = result.cameras[0].data.thermal
    assert model.model == "SIMPLE_RADIAL" and (model.width, model.height) == (2832, 2128)
    cam = model.to_camera()
    ref = next(iter(pycolmap.Reconstruction(str(dataset(*CASTLE, "bin"))).cameras.values()))
    assert cam.params == tuple(ref.params)  # exact float64, not the float32 vector
    # rendering the point cloud evaluates the geometry nodes into points
    depsgraph = blender.context.evaluated_depsgraph_get()
    evaluated = pts.evaluated_get(depsgraph)
    assert evaluated.data is not None


def test_set_active_camera_operator(blender):
    from thermal_twin.thermal_addon.scene.colmap_import import import_colmap

    result = import_colmap(dataset(*CASTLE, "not_shared_txt"))
    obj = result.cameras[3]
    blender.context.view_layer.objects.active = obj
    assert blender.ops.thermal.set_active_camera() == {"FINISHED"}
    scene = blender.context.scene
    assert scene.camera == obj
    assert (scene.render.resolution_x, scene.render.resolution_y) == (2832, 2128)


def test_colmap4_dji_model_imports(blender):
    from thermal_twin.thermal_addon.scene.colmap_import import import_colmap

    result = import_colmap(dataset("dji_m2ea_nadir", "colmap_sparse"))
    assert len(result.cameras) == 33
    assert result.cameras[0].data.thermal.model == "OPENCV"


def _counts(bpy):
    return {k: len(getattr(bpy.data, k)) for k in ("objects", "cameras", "meshes", "materials", "node_groups",
                                                   "collections", "images")}


@pytest.mark.parametrize("damage", ["truncate_points", "garble_cameras", "missing"])
def test_failed_import_leaves_nothing(blender, tmp_path, damage):
    copy = tmp_path / "model"
    shutil.copytree(dataset(*CASTLE, "bin"), copy)
    if damage == "truncate_points":
        data = (copy / "points3D.bin").read_bytes()
        (copy / "points3D.bin").write_bytes(data[:-7])
    elif damage == "garble_cameras":
        data = bytearray((copy / "cameras.bin").read_bytes())
        data[12:16] = (99).to_bytes(4, "little")  # model id 99 does not exist
        (copy / "cameras.bin").write_bytes(bytes(data))
    else:
        (copy / "images.bin").unlink()
    before = _counts(blender)
    with pytest.raises(RuntimeError) as err:  # an ERROR report + CANCELLED raises in background mode
        blender.ops.thermal.import_colmap(directory=str(copy))
    assert str(copy) in str(err.value)
    assert _counts(blender) == before


def test_failure_while_building_rolls_back(blender, monkeypatch):
    """A failure after some objects exist (here: in the point cloud step) removes all of them."""
    from thermal_twin.thermal_addon.scene import colmap_import, point_cloud

    def boom(*args, **kwargs):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(point_cloud, "create_point_cloud", boom)
    before = _counts(blender)
    with pytest.raises(RuntimeError, match="simulated"):
        colmap_import.import_colmap(dataset(*CASTLE, "bin"))
    assert _counts(blender) == before


FACADE = ("sample_scenes", "facade")


def _facade_file(name):
    from conftest import ROOT

    return ROOT.joinpath(*FACADE, name)


@pytest.mark.parametrize("fmt", ["obj", "ply", "stl", "glb"])
def test_import_mesh_formats_keep_coordinates_uvs_and_names(blender, tmp_path, fmt):
    import trimesh

    from thermal_twin.thermal_addon.scene.mesh_import import import_mesh

    obj_path = _facade_file("mesh.obj")
    if fmt == "obj":
        path = obj_path
    elif fmt == "ply":
        path = _facade_file("mesh_no_uv.ply")
    else:
        # our OBJ pairs vertex i with UV i: build the mesh with its UVs (trimesh's OBJ loader drops
        # them when it merges several materials into one mesh)
        lines = obj_path.read_text().splitlines()
        v = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("v ")])
        vt = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("vt ")])
        f = np.array([[int(c.split("/")[0]) - 1 for c in ln.split()[1:]] for ln in lines if ln.startswith("f ")])
        mesh = trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=vt), process=False)
        path = tmp_path / f"facade.{fmt}"
        mesh.export(path)
    objects = import_mesh(path, split=(fmt == "obj"))
    verts = np.concatenate([np.array([o.matrix_world @ v.co for v in o.data.vertices]) for o in objects])
    # file coordinates kept as they are (the facade spans x 0..12 at y <= 0.05, z 0..9.5)
    assert verts[:, 0].min() == pytest.approx(-2.0, abs=1e-4) and verts[:, 0].max() == pytest.approx(14.0, abs=1e-4)
    assert verts[:, 2].min() == pytest.approx(0.0, abs=1e-4) and verts[:, 2].max() == pytest.approx(9.5, abs=1e-4)
    assert verts[:, 1].min() == pytest.approx(-10.0, abs=1e-4)
    if fmt == "obj":  # groups become objects named for the components, UVs kept
        names = {o.name for o in objects}
        assert {"wall", "door", "balcony", "roof", "ground", "window_3"} <= names
        assert all(o.data.uv_layers for o in objects)
    if fmt == "glb":  # glTF keeps the UVs, exactly
        (only,) = objects
        uv = np.empty(len(only.data.loops) * 2, np.float32)
        only.data.uv_layers.active.data.foreach_get("uv", uv)
        assert abs(uv.reshape(-1, 2)[:, 0].max() - vt[:, 0].max()) < 1e-6
    if fmt == "ply":
        assert not objects[0].data.uv_layers


@pytest.mark.parametrize("damage", ["missing", "empty", "garbled", "suffix"])
def test_failed_mesh_import_leaves_nothing(blender, tmp_path, damage):
    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.scene.mesh_import import import_mesh

    path = tmp_path / ("mesh.xyz" if damage == "suffix" else "mesh.ply")
    if damage == "empty":
        path.write_bytes(b"")
    elif damage == "garbled":
        data = _facade_file("mesh_no_uv.ply").read_bytes()
        path.write_bytes(data[:400] + b"\x00garbage" * 50)
    elif damage == "suffix":
        path.write_text("nothing")
    before = _counts(blender)
    with pytest.raises(InputError) as err:
        import_mesh(path)
    assert str(path) in str(err.value)
    assert _counts(blender) == before


def test_unwrap_adds_a_uv_map_only_when_there_is_none(blender):
    from thermal_twin.thermal_addon.scene.bake import ensure_uv
    from thermal_twin.thermal_addon.scene.mesh_import import import_mesh

    (ply,) = import_mesh(_facade_file("mesh_no_uv.ply"))
    (obj,) = import_mesh(_facade_file("mesh.obj"), split=False)
    blender.context.view_layer.objects.active = None
    for o in blender.context.view_layer.objects:
        o.select_set(False)
    assert ensure_uv(ply) == "ThermalUV"
    uv = np.empty(len(ply.data.loops) * 2, np.float32)
    ply.data.uv_layers["ThermalUV"].data.foreach_get("uv", uv)
    assert 0.0 <= uv.min() and uv.max() <= 1.0 and np.ptp(uv) > 0.5  # a real unwrap, inside the tile
    before = [uv.name for uv in obj.data.uv_layers]
    assert ensure_uv(obj) == before[0] and [uv.name for uv in obj.data.uv_layers] == before  # untouched
    # the selection and active object are as they were
    assert blender.context.view_layer.objects.active is None
    assert not any(o.select_get() for o in blender.context.view_layer.objects)
