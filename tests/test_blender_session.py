"""A Blender user's session through the operators: the twin survives Save and Undo, and the panel
refuses what `thermal bake` refuses, leaving the scene as it was.

Undo steps are pushed where Blender's UI pushes them (after each operator with UNDO in its
bl_options, and after a property edit): bpy run as a module does not push them itself.
"""

import math

import numpy as np
import pytest
from conftest import ROOT, tiny_survey_copy

pytestmark = pytest.mark.blender
TINY = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"
PROBES = [(0.5, -0.2, 0.6), (-0.2, -0.5, 0.4), (0.1, 0.2, 1.0), (-0.3, 0.1, 1.0), (0.5, 0.3, 0.2)]


def _pixels(image) -> np.ndarray:
    buf = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(buf)
    return buf


def _load(bpy, resolution=64):
    bpy.ops.ed.undo_push(message="initial")  # the first step after a reset is the file as read
    bpy.context.scene.thermal.survey_path = str(TINY)
    assert bpy.ops.thermal.add_projectors() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Add Thermal Projectors")
    bpy.context.scene.thermal.resolution = resolution
    return bpy.context.active_object


def _bake(bpy):
    assert bpy.ops.thermal.bake_texture() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Bake Thermal Texture")


def _scene_state(bpy):
    """What a refused operator must leave as it was: every datablock, the target's modifiers and
    UV maps, the last result, the projectors' offsets, the object mode."""
    state = {kind: sorted(i.name for i in getattr(bpy.data, kind))
             for kind in ("objects", "meshes", "images", "materials", "lights", "node_groups", "collections")}
    state["modifiers"] = {o.name: [m.name for m in o.modifiers] for o in bpy.data.objects}
    state["uv"] = {m.name: [u.name for u in m.uv_layers] for m in bpy.data.meshes}
    state["last_result"] = bpy.context.scene.thermal.last_result
    state["offsets"] = [lt.thermal.offset for lt in bpy.data.lights]
    state["mode"] = bpy.context.mode
    return state


def _refused(bpy, call, *words):
    """call() returns CANCELLED, reports an ERROR containing every word, and changes nothing."""
    before = _scene_state(bpy)
    with pytest.raises(RuntimeError) as err:  # bpy raises an operator's ERROR report (CANCELLED) as RuntimeError
        call()
    message = str(err.value)
    for word in words:
        assert word in message, message
    assert _scene_state(bpy) == before
    return message


def test_save_and_reopen_keeps_every_generated_image(blender, tmp_path):
    _load(blender)
    scene = blender.context.scene
    scene.thermal.probe_radius = 0.1
    _bake(blender)
    for x, y, z in PROBES:
        assert blender.ops.thermal.add_probe(location=(x, y, z), temperature_c=20 + 3 * x - 2 * y + 4 * z) == {
            "FINISHED"}
    assert blender.ops.thermal.fit_radiometry() == {"FINISHED"}
    assert blender.ops.thermal.apply_radiometry() == {"FINISHED"}
    saved = {image.name: (_pixels(image), image.is_float) for image in blender.data.images}
    for name in ("Thermal Temperature", "Thermal Temperature C", "Thermal Views", "Thermal Calibration Plot",
                 "Thermal Colormap"):
        assert name in saved, sorted(saved)
    projector_images = [n for n in saved if n.startswith("Thermal view_")]
    assert len(projector_images) == 8
    texture = saved["Thermal Temperature"][0]
    assert np.isfinite(texture).sum() > 1000 and np.isnan(texture).any()  # values and no-data both survive
    path = tmp_path / "session.blend"
    blender.ops.wm.save_as_mainfile(filepath=str(path))  # as File > Save: no packing by the caller
    blender.ops.wm.read_homefile(use_empty=True)
    assert "Thermal Temperature" not in blender.data.images
    blender.ops.wm.open_mainfile(filepath=str(path))
    for name, (pixels, is_float) in saved.items():
        again = _pixels(blender.data.images[name])
        assert again.shape == pixels.shape, name
        if is_float:  # packed as full-float OpenEXR: bit for bit, NaN where there was NaN
            assert np.array_equal(again, pixels, equal_nan=True), name
        else:  # 8-bit PNG: one step of 1/255
            assert np.abs(again - pixels).max() <= 1.0 / 255 + 1e-6, name
    # and the reopened projectors still project: the same bake again
    assert blender.context.active_object.type == "MESH"
    _bake(blender)
    assert np.array_equal(_pixels(blender.data.images["Thermal Temperature"]), texture, equal_nan=True)


def test_undo_and_redo_keep_the_projector_images(blender):
    from thermal_twin.thermal_addon.scene.projectors import projectors

    user = blender.data.images.new("My Canvas", 4, 4)  # the user's own generated image: theirs, not packed
    user.use_fake_user = True
    _load(blender)
    assert blender.data.images["My Canvas"].packed_file is None
    images = {i.name: _pixels(i) for i in blender.data.images if i.name != "My Canvas"}
    assert len(images) == 9  # 8 projector images and the colour map
    assert blender.ops.ed.undo() == {"FINISHED"}
    assert not projectors(blender.context.scene) and [i.name for i in blender.data.images] == ["My Canvas"]
    assert blender.ops.ed.redo() == {"FINISHED"}
    assert len(projectors(blender.context.scene)) == 8
    for name, pixels in images.items():
        assert np.array_equal(_pixels(blender.data.images[name]), pixels, equal_nan=True), name


def test_a_bake_is_one_undo_step(blender):
    name = _load(blender).name  # undo replaces the Python objects: look them up again by name
    _bake(blender)
    texture = _pixels(blender.data.images["Thermal Temperature"])
    blender.context.scene.thermal.display_max = 35.0  # a later step
    blender.ops.ed.undo_push(message="Max")
    assert blender.ops.ed.undo() == {"FINISHED"}  # undoes the later step only
    target = blender.data.objects[name]
    assert "Thermal Review" in target.modifiers
    assert np.array_equal(_pixels(blender.data.images["Thermal Temperature"]), texture, equal_nan=True)
    assert blender.ops.ed.undo() == {"FINISHED"}  # undoes the bake, whole
    target = blender.data.objects[name]
    assert "Thermal Temperature" not in blender.data.images and "Thermal Views" not in blender.data.images
    assert "Thermal Review" not in target.modifiers and "Thermal Review" not in blender.data.materials
    assert len([i for i in blender.data.images if i.name.startswith("Thermal view_")]) == 8
    assert blender.ops.ed.redo() == {"FINISHED"}  # and back
    assert np.array_equal(_pixels(blender.data.images["Thermal Temperature"]), texture, equal_nan=True)


def test_a_survey_in_degrees_c_bakes_a_texture_labelled_c(blender):
    from thermal_twin.thermal_addon.scene.bake_result import image_units, temperature_image

    _load(blender)
    assert blender.context.scene.thermal.values_unit == "C"  # [thermal] values = "celsius"
    _bake(blender)
    assert image_units(temperature_image()) == "C"


def test_the_bake_refuses_min_views_above_the_views(blender):
    _load(blender)
    blender.context.scene.thermal.min_views = 1000
    _refused(blender, blender.ops.thermal.bake_texture, "Min Views = 1000", "8 views")


def test_the_bake_refuses_a_mesh_no_view_sees(blender):
    target = _load(blender)
    target.location = (500.0, 0.0, 0.0)  # behind or outside every camera
    _refused(blender, blender.ops.thermal.bake_texture, "no texel of the mesh was seen")


def test_the_bake_refuses_a_blank_projector_image_and_names_it(blender):
    from thermal_twin.thermal_addon.scene.projectors import projectors

    _load(blender)
    light = projectors(blender.context.scene)[3]
    image = light.data.thermal.image
    image.pixels.foreach_set(np.zeros(len(image.pixels), np.float32))  # pixels lost, as an unpacked save loses them
    message = _refused(blender, blender.ops.thermal.bake_texture, light.name, "blank")
    assert projectors(blender.context.scene)[2].name not in message  # only the blank one is named


def test_the_bake_refuses_a_mesh_without_faces(blender):
    _load(blender)
    mesh = blender.data.meshes.new("Only Points")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [])
    obj = blender.data.objects.new("Only Points", mesh)
    blender.context.scene.collection.objects.link(obj)
    blender.context.view_layer.objects.active = obj
    _refused(blender, blender.ops.thermal.bake_texture, "Only Points", "no faces")
    assert blender.context.mode == "OBJECT" and not mesh.uv_layers


def test_gpu_device_is_not_asked_for_with_the_projection_engine(blender):
    _load(blender)
    s = blender.context.scene.thermal
    s.engine, s.device = "projection", "GPU"  # the panel greys Device out for this engine
    _bake(blender)
    assert "Baked 8 views" in s.last_result and math.isfinite(s.display_min)


def test_a_gui_bake_leaves_the_scene_review_ready(blender):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    target = _load(blender)
    _bake(blender)
    scene = blender.context.scene
    cam = scene.camera
    assert cam is not None and cam.name == "Thermal Twin View"
    assert scene.render.engine == "CYCLES" and scene.view_settings.view_transform == "Standard"
    legend = blender.data.objects["Thermal Legend"]
    assert legend.parent == cam
    points = [o for o in blender.data.objects if o.type in ("MESH", "POINTCLOUD") and o.users_collection
              and o.users_collection[0].get("thermal_kind") == "Points"]
    assert points and all(o.hide_render for o in points) and not any(o.hide_viewport for o in points)
    blender.context.view_layer.update()
    # every vertex of the twin is inside the review camera's frame (Blender's own projection)
    for vertex in target.data.vertices:
        x, y, depth = world_to_camera_view(scene, cam, target.matrix_world @ Vector(vertex.co))
        assert 0.0 < x < 1.0 and 0.0 < y < 1.0 and depth > 0, (x, y, depth)
    # the button does the same on its own, after the user moved things about
    scene.camera, scene.render.engine = None, "BLENDER_WORKBENCH"
    assert blender.ops.thermal.make_review_ready() == {"FINISHED"}
    assert scene.camera == cam and scene.render.engine == "CYCLES"


def test_make_review_ready_needs_a_baked_twin(blender):
    _load(blender)
    assert not blender.ops.thermal.make_review_ready.poll()


def test_a_stale_running_flag_is_cleared_on_load_and_by_the_reset(blender, tmp_path):
    _load(blender)
    s = blender.context.scene.thermal
    s.running = True  # as a crash in the middle of a job leaves it
    assert not blender.ops.thermal.bake_texture.poll()
    path = tmp_path / "crashed.blend"
    blender.ops.wm.save_as_mainfile(filepath=str(path))
    blender.ops.wm.open_mainfile(filepath=str(path))
    assert blender.context.scene.thermal.running is False
    assert blender.ops.thermal.bake_texture.poll()
    blender.context.scene.thermal.running = True
    assert blender.ops.thermal.reset_job_state() == {"FINISHED"}
    assert blender.context.scene.thermal.running is False and blender.ops.thermal.bake_texture.poll()


def test_every_operator_is_in_the_thermal_twin_menu(blender):
    import thermal_twin.operators as operators
    from thermal_twin.panels import menu

    listed = [idname for _, idnames in menu.SECTIONS for idname in idnames]
    assert len(listed) == len(set(listed))
    assert set(listed) == {cls.bl_idname for cls in operators.classes}
    labels = [cls.bl_label for cls in operators.classes]  # F3 lists labels alone: each says what it does
    assert len(labels) == len(set(labels)) and "Thermal Sequence Snapshot" in labels and "Snapshot" not in labels
    class Layout:  # records what a menu draws
        def __init__(self):
            self.drawn = []

        def operator(self, idname, **kwargs):
            self.drawn.append(idname)

        menu = operator

    for section in menu.SECTION_MENUS:
        assert hasattr(blender.types, section.bl_idname)
        layout = Layout()
        section.draw(type("M", (), {"layout": layout})(), blender.context)
        assert layout.drawn
        for idname in layout.drawn:  # each entry is a registered operator with a label of its own
            category, name = idname.split(".")
            assert getattr(getattr(blender.ops, category), name).get_rna_type().name
    layout = Layout()
    menu.draw_header(type("H", (), {"layout": layout})(), blender.context)  # the header shows the top menu
    assert layout.drawn == ["VIEW3D_MT_thermal_twin"]
    assert menu.draw_header in blender.types.VIEW3D_MT_editor_menus._dyn_ui_initialize()


def test_correspondences_refuse_nan_and_a_line_of_points(blender):
    from thermal_twin.thermal_addon.base.conventions import cam_from_world_of_blender
    from thermal_twin.thermal_addon.scene.projectors import projectors

    _load(blender)
    scene = blender.context.scene
    proj = projectors(scene)[0]
    blender.context.view_layer.objects.active = proj
    _refused(blender, lambda: blender.ops.thermal.add_correspondence_point(location=(math.nan, 0, 0)), "not a finite")
    _refused(blender, lambda: blender.ops.thermal.pick_correspondence_pixel(pixel=(math.nan, 5)), "not a finite")
    assert len(scene.thermal.correspondences) == 0
    # six points on one line (an edge of the cube), with their true pixels: a pose is not determined
    truth = cam_from_world_of_blender(np.array(proj.matrix_world))
    camera = proj.data.thermal.camera.to_camera()
    line = np.array([(0.5, -0.5 + 0.2 * k, 1.0) for k in range(6)])
    pixels = camera.img_from_cam(truth.apply(line))
    assert np.isfinite(pixels).all()
    for point, pixel in zip(line, pixels):
        assert blender.ops.thermal.add_correspondence_point(location=tuple(point)) == {"FINISHED"}
        assert blender.ops.thermal.pick_correspondence_pixel(pixel=tuple(pixel)) == {"FINISHED"}
    before = np.array(proj.matrix_world)
    _refused(blender, blender.ops.thermal.solve_thermal_pose, "one line")
    assert np.array_equal(np.array(proj.matrix_world), before)  # the projector did not move


def test_projector_camera_edits_keep_a_valid_camera_and_the_model_switch_converts(blender):
    import pycolmap

    from thermal_twin.thermal_addon.scene.projectors import MODEL_NODE, projectors

    _load(blender)
    light = projectors(blender.context.scene)[0]
    cam = light.data.thermal.camera
    node = light.data.node_tree.nodes[MODEL_NODE]
    assert cam.model == "PINHOLE"
    pinhole = cam.to_camera()
    for bad in (math.nan, -100.0):  # a NaN or negative focal length is put back, as a bound would
        cam.params[0] = bad
        assert cam.params[0] == pytest.approx(pinhole.params[0]) and cam.to_camera() == pinhole
        assert node.inputs["fx"].default_value == pytest.approx(pinhole.params[0])
    cam.params[1] = pinhole.params[1] + 5.0  # a valid edit goes through, live
    assert node.inputs["fy"].default_value == pytest.approx(pinhole.params[1] + 5.0)
    cam.model = "FULL_OPENCV"  # the parameters follow the model: same intrinsics, no distortion
    full = cam.to_camera()
    assert full.model == "FULL_OPENCV" and len(full.params) == 12 and not any(full.params[4:])
    edited = pinhole.params[:1] + (pinhole.params[1] + 5.0,) + pinhole.params[2:]
    assert full.params[:4] == pytest.approx(edited, rel=1e-6)
    # pycolmap projects points through both models to the same pixels
    points = np.array([[0.1, -0.2, 2.0], [-0.4, 0.3, 3.0], [0.0, 0.0, 1.5]])
    a = pycolmap.Camera(model="PINHOLE", width=pinhole.width, height=pinhole.height, params=list(edited))
    b = pycolmap.Camera(model="FULL_OPENCV", width=full.width, height=full.height, params=list(full.params))
    assert np.allclose(a.img_from_cam(points), b.img_from_cam(points), atol=1e-6)
    cam.model = "SIMPLE_PINHOLE"  # and onwards: one focal length, the mean of the two
    assert cam.to_camera().params[0] == pytest.approx((edited[0] + edited[1]) / 2, rel=1e-6)


def test_nan_is_not_taken_by_the_panels_number_fields(blender):
    _load(blender)
    s = blender.context.scene.thermal
    row = s.components.add()
    for owner, name, fallback in ((s, "boundary_margin", 0.0), (s, "probe_radius", 0.03),
                                  (s, "min_anomaly_area", 0.01), (s, "max_incidence_deg", 60.0),
                                  (s, "display_max", 40.0), (row, "emissivity", 0.95), (row, "warm_c", 3.0)):
        setattr(owner, name, math.nan)  # Blender's min/max let NaN through (inf they clamp to float32's max)
        assert getattr(owner, name) == pytest.approx(fallback), name
    assert math.isnan(s.air_temperature_c)  # NaN is this one's meaning (no emissivity correction): kept


def test_nan_operator_inputs_are_refused(blender, tmp_path):
    _load(blender)
    _refused(blender, lambda: blender.ops.thermal.add_probe(location=(math.nan, 0, 0), temperature_c=20.0),
             "Probe location", "finite")
    _refused(blender, lambda: blender.ops.thermal.add_probe(location=(0.5, 0, 0.5), temperature_c=math.nan),
             "Probe temperature", "finite")
    colmap = ROOT / "sample_scenes" / "tiny" / "pinhole" / "colmap" / "sparse" / "0"
    _refused(blender, lambda: blender.ops.thermal.import_colmap(directory=str(colmap), point_radius=math.nan),
             "Point Radius", "finite")
    _refused(blender, lambda: blender.ops.thermal.point_profile(location=(0, math.nan, 0)), "finite")


def test_write_report_refuses_a_folder_it_cannot_write(blender, tmp_path):
    _load(blender)
    _bake(blender)
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    _refused(blender, lambda: blender.ops.thermal.write_report(directory=str(blocker / "report")),
             "cannot be made", str(blocker))
    _refused(blender, lambda: blender.ops.thermal.write_report(directory=str(blocker)), "is a file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_survey_probes_reach_the_calibration_panel_and_write_line_keeps_the_table(blender, tmp_path):
    import tomllib


    rows = "".join(f"{x},{y},{z},{20 + 3 * x - 2 * y + 4 * z}\n" for x, y, z in PROBES)
    (tmp_path / "probes.csv").write_text("x,y,z,temperature_c\n" + rows)
    survey = tiny_survey_copy(tmp_path)
    survey.write_text(survey.read_text().replace('values = "celsius"', 'values = "raw"')
                      + '\n[radiometry]\nprobes = "probes.csv"\nair_temperature_c = 5.5\n')
    blender.ops.ed.undo_push(message="initial")
    s = blender.context.scene.thermal
    s.survey_path = str(survey)
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    assert [tuple(round(v, 6) for v in p.location) for p in s.probes] == [tuple(map(float, p)) for p in PROBES]
    assert [p.temperature_c for p in s.probes] == pytest.approx([20 + 3 * x - 2 * y + 4 * z for x, y, z in PROBES])
    assert s.values_unit == "raw"
    # statistics before calibration are labelled raw
    s.resolution, s.probe_radius = 64, 0.1
    _bake(blender)
    assert blender.ops.thermal.inspect_components() == {"FINISHED"}
    assert s.statistics_units == "raw"
    # a second run does not load them twice, and keeps the Bake panel as the user set it
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    assert len(s.probes) == len(PROBES) and s.resolution == 64
    _bake(blender)  # the second run removed the bake with the mesh it replaced
    assert blender.ops.thermal.fit_radiometry() == {"FINISHED"}
    assert blender.ops.thermal.write_radiometry() == {"FINISHED"}
    text = survey.read_text()
    table = tomllib.loads(text)["radiometry"]
    assert set(table) == {"slope", "intercept", "air_temperature_c"} and table["air_temperature_c"] == 5.5
    assert "# fitted from probes = 'probes.csv'" in text
    # the line is written with the digits the float32 fit holds, no more
    assert np.float32(table["slope"]) == np.float32(s.slope) and len(repr(table["slope"])) <= 10
    assert np.float32(table["intercept"]) == np.float32(s.intercept)


def test_write_camera_and_rig_round_to_what_blender_holds(blender, tmp_path):
    import tomllib

    from thermal_twin.thermal_addon.scene.projectors import projectors

    survey = tiny_survey_copy(tmp_path)
    blender.ops.ed.undo_push(message="initial")
    blender.context.scene.thermal.survey_path = str(survey)
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    light = projectors(blender.context.scene)[0]
    light.data.thermal.camera.params[0] = 500.0001171978131  # float32 keeps 500.0001171875
    blender.context.view_layer.objects.active = light
    assert blender.ops.thermal.write_camera_rig() == {"FINISHED"}
    text = survey.read_text()
    data = tomllib.loads(text)
    # the shortest decimals that give the float32 values back (500.00012 is the float32 nearest to 500.0001...)
    assert "params = [500.00012, 141.0, 81.3, 63.2]" in text
    assert np.float32(data["thermal"]["camera"]["params"][0]) == np.float32(light.data.thermal.camera.params[0])
    # the tiny survey's projectors sit on their cameras: the rig is the identity, float32 noise rounded away
    rig = data["thermal"]["rig"]
    assert rig == {"rotation_wxyz": [1.0, 0.0, 0.0, 0.0], "translation": [0.0, 0.0, 0.0]}


def _inventory(bpy):
    return {kind: sorted(i.name for i in getattr(bpy.data, kind))
            for kind in ("objects", "cameras", "lights", "meshes", "images", "materials", "pointclouds")} | {
        "components": [c.name for c in bpy.context.scene.thermal.components]}


def test_add_thermal_projectors_again_replaces_what_is_there(blender):
    _load(blender)
    first = _inventory(blender)
    assert not any(".00" in name for names in first.values() for name in names), first
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    assert _inventory(blender) == first  # the same objects, images and components, not copies
    # after Import COLMAP, the same: its cameras and points are the ones the survey's run replaces
    blender.ops.wm.read_homefile(use_empty=True)
    colmap = ROOT / "sample_scenes" / "tiny" / "pinhole" / "colmap" / "sparse" / "0"
    assert blender.ops.thermal.import_colmap(directory=str(colmap)) == {"FINISHED"}
    blender.context.scene.thermal.survey_path = str(TINY)
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    assert _inventory(blender) == first


def test_add_thermal_projectors_after_a_bake_removes_the_bake_with_the_mesh(blender, capsys):
    """The bake's textures were made on the mesh a second run replaces: they go with it (and the
    anomalies found on them), the run says so, the report and statistics wait for a new bake, and
    the bake again gives the same texture."""
    _load(blender)
    _bake(blender)
    texture = _pixels(blender.data.images["Thermal Temperature"])
    for row in blender.context.scene.thermal.components:
        row.warm_c = row.cold_c = 0.2  # some anomalies to find
    assert blender.ops.thermal.inspect_components() == {"FINISHED"}
    assert len(blender.context.scene.thermal.anomalies) > 0
    capsys.readouterr()
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    assert "the bake on the replaced mesh was removed with it: bake again" in capsys.readouterr().out
    names = {i.name for i in blender.data.images} | {m.name for m in blender.data.materials}
    assert not names & {"Thermal Temperature", "Thermal Views", "Thermal Review"}
    assert not any(" (replaced)" in n for n in names)
    assert len(blender.context.scene.thermal.anomalies) == 0
    assert not [o for o in blender.data.objects if o.get("thermal_anomaly")]
    assert not blender.ops.thermal.write_report.poll() and not blender.ops.thermal.inspect_components.poll()
    _bake(blender)
    assert np.array_equal(_pixels(blender.data.images["Thermal Temperature"]), texture, equal_nan=True)


def test_the_bake_refuses_a_projector_whose_image_was_removed(blender):
    from thermal_twin.thermal_addon.scene.projectors import projectors

    _load(blender)
    light = projectors(blender.context.scene)[5]
    blender.data.images.remove(light.data.thermal.image)  # as deleting it in the Blender File view does
    _refused(blender, blender.ops.thermal.bake_texture, light.name, "no image")


def test_the_modal_bake_is_one_undo_step_and_refuses_an_empty_twin(blender):
    """The path the panel's button takes (invoke, then one view per timer tick)."""
    from test_bake_scene_intact import _ModalDriver

    name = _load(blender).name
    assert _ModalDriver(blender).run() == {"FINISHED"}
    blender.ops.ed.undo_push(message="Bake Thermal Texture")
    assert blender.data.images["Thermal Temperature"].packed_file is not None  # packed before the undo step
    texture = _pixels(blender.data.images["Thermal Temperature"])
    assert blender.ops.ed.undo() == {"FINISHED"}
    assert "Thermal Temperature" not in blender.data.images
    assert blender.ops.ed.redo() == {"FINISHED"}
    assert np.array_equal(_pixels(blender.data.images["Thermal Temperature"]), texture, equal_nan=True)
    # a twin no view sees: an ERROR, the job ended, the scene as it was
    blender.data.objects[name].location = (500.0, 0.0, 0.0)
    before = _scene_state(blender)
    driver = _ModalDriver(blender)
    assert driver.run() == {"CANCELLED"}
    assert [kind for kind, _ in driver.reports] == ["ERROR"] and "no texel" in driver.reports[0][1]
    assert blender.context.scene.thermal.running is False and _scene_state(blender) == before


def _rna(struct):
    """Every property of an RNA struct, nested groups and collections as lists, datablocks by name
    and floats by repr (so NaN, which several of ours mean, compares equal to itself)."""
    out = {}
    for prop in struct.bl_rna.properties:
        key = prop.identifier
        if key == "rna_type":
            continue
        value = getattr(struct, key)
        if prop.type == "COLLECTION":
            out[key] = [_rna(item) for item in value]
        elif prop.type == "POINTER":
            out[key] = getattr(value, "name", None) if isinstance(value, blender_id()) or value is None \
                else _rna(value)
        elif prop.type == "FLOAT":
            out[key] = repr(tuple(value)) if getattr(prop, "is_array", False) else repr(value)
        else:
            out[key] = tuple(value) if getattr(prop, "is_array", False) else value
    return out


def blender_id():
    import bpy

    return bpy.types.ID


def _whole_scene(bpy):
    """All a failed run could have touched: every datablock by kind, each object's placement, data,
    parent, collections, modifiers and visibility, each mesh's size, UV maps and materials, every
    image's size and pixels, the projectors' settings, the scene's thermal settings (components,
    probes, the Bake panel), the active object, the selection and the mode."""
    import hashlib

    kinds = ("objects", "cameras", "lights", "meshes", "pointclouds", "images", "materials", "node_groups",
             "collections", "textures")
    state = {kind: sorted(i.name for i in getattr(bpy.data, kind)) for kind in kinds}
    state["objects_detail"] = {
        o.name: (tuple(tuple(round(v, 9) for v in row) for row in o.matrix_world), o.data and o.data.name,
                 o.parent and o.parent.name, sorted(c.name for c in o.users_collection),
                 [m.name for m in o.modifiers], o.hide_render, o.hide_viewport)
        for o in bpy.data.objects}
    state["meshes_detail"] = {m.name: (len(m.vertices), len(m.polygons), [u.name for u in m.uv_layers],
                                       [x and x.name for x in m.materials]) for m in bpy.data.meshes}
    state["pixels"] = {i.name: (tuple(i.size), hashlib.sha256(_pixels(i).tobytes()).hexdigest())
                       for i in bpy.data.images}
    state["lights_detail"] = {lt.name: _rna(lt.thermal) for lt in bpy.data.lights}
    state["collections_detail"] = {c.name: sorted(o.name for o in c.objects) for c in bpy.data.collections}
    state["settings"] = _rna(bpy.context.scene.thermal)
    layer = bpy.context.view_layer
    state["active"] = layer.objects.active and layer.objects.active.name
    state["selected"] = sorted(o.name for o in layer.objects if o.select_get())
    state["mode"] = bpy.context.mode
    return state


def _spoil_image(survey):
    (survey.parent / "thermal" / "view_05.exr").write_bytes(b"v/1\x01 cut short")  # the sixth of eight views


def _spoil_mesh(survey):
    (survey.parent / "mesh.obj").write_text("v 0 0 0\nf 1 7 9\n")  # a face on vertices that do not exist


def _spoil_toml(survey):
    survey.write_text(survey.read_text() + "\n[bake\n")


def _spoil_probes(survey):
    (survey.parent / "probes.csv").write_text("x,y,z,temperature_c\n0.5,-0.2,zero,20\n")


@pytest.mark.parametrize("spoil, words", [
    (_spoil_image, ["view_05.exr"]),
    (_spoil_mesh, ["mesh.obj"]),
    (_spoil_toml, ["survey.toml"]),
    (_spoil_probes, ["probes.csv"]),
])
def test_a_failed_second_add_projectors_leaves_the_scene_as_it_was(blender, tiny, spoil, words):
    """Add Thermal Projectors, a bake, some edits; the survey is then changed (new component
    settings and air temperature, which a run applies as it goes) and one of its files spoiled:
    the second run is an ERROR naming the file, and every datablock, pixel and setting is as it was."""
    rows = "".join(f"{x},{y},{z},{20 + 3 * x - 2 * y + 4 * z}\n" for x, y, z in PROBES)
    (tiny / "probes.csv").write_text("x,y,z,temperature_c\n" + rows)
    survey = tiny / "survey.toml"
    survey.write_text(survey.read_text() + '\n[radiometry]\nprobes = "probes.csv"\n')
    blender.ops.ed.undo_push(message="initial")
    s = blender.context.scene.thermal
    s.survey_path = str(survey)
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    s.resolution = 64
    _bake(blender)
    s.components[0].emissivity = 0.9  # the user's own edits since
    s.min_anomaly_area = 0.02
    survey.write_text(survey.read_text().replace("[radiometry]\n", "[radiometry]\nair_temperature_c = 7.5\n")
                      + "\n[components]\nemissivity = 0.5\nmin_anomaly_area_m2 = 0.3\n")
    spoil(survey)
    before = _whole_scene(blender)
    with pytest.raises(RuntimeError) as err:
        blender.ops.thermal.add_projectors()
    for word in words:
        assert word in str(err.value), str(err.value)
    assert "Traceback" not in str(err.value)
    after = _whole_scene(blender)
    assert after == before, _differences(before, after)


def _differences(a, b, where=""):
    """Where two nested states differ, as paths with both values (an assertion message)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b), key=str) for d in _differences(a.get(k), b.get(k), f"{where}/{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for k, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{where}[{k}]")]
    return [] if a == b else [(where, a, b)]


def test_a_bake_prints_no_baking_map_notice_per_view(blender, capsys):
    """Cycles' bake reports 'Baking map saved to internal image' on every call, and bpy prints an
    operator's reports to sys.stdout (11 lines for these 8 views before): the bake through the
    operator prints its own summary once and none of those; whatever else is printed passes."""
    from thermal_twin.thermal_addon.scene.bake import without_bake_notice

    _load(blender)
    assert blender.context.scene.thermal.engine == "cameralight"  # the engine that bakes with Cycles
    capsys.readouterr()
    _bake(blender)
    out, err = capsys.readouterr()
    assert "Baking map saved" not in out + err, out
    assert out.count("Info: Baked 8 views") == 1, out
    with without_bake_notice():
        print("Info: Baking map saved to internal image, save it externally or pack it")
        print("Warning: something else")
    assert capsys.readouterr().out == "Warning: something else\n"


class _ProgressBar:
    """Records the progress calls a job makes on the window manager (silent in background mode)."""

    def __init__(self):
        self.calls = []

    def progress_begin(self, low, high):
        self.calls.append(("begin", low, high))

    def progress_update(self, value):
        self.calls.append(("update", value))

    def progress_end(self):
        self.calls.append(("end",))

    def status_text_set(self, text):
        self.calls.append(("status", text))

    def updates(self):
        return [c[1] for c in self.calls if c[0] == "update"]


@pytest.fixture
def progress_bar(monkeypatch):
    import thermal_twin.operators._run_job as run_job

    bar = _ProgressBar()
    monkeypatch.setattr(run_job, "progress_bar", lambda context: bar)
    return bar


def _framed(bar):
    """The bar begun once (0-100 %), ended once, the last call; updates never going back."""
    assert bar.calls[0] == ("begin", 0, 100) and bar.calls[-1] == ("end",), bar.calls
    assert [c[0] for c in bar.calls].count("begin") == 1 and [c[0] for c in bar.calls].count("end") == 1
    assert bar.updates() == sorted(bar.updates()), bar.calls


def test_add_thermal_projectors_shows_progress_per_projector(blender, tiny, progress_bar):
    blender.context.scene.thermal.survey_path = str(tiny / "survey.toml")
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    _framed(progress_bar)
    assert progress_bar.updates() == [int(100 * k / 8) for k in range(1, 9)]  # one per projector, to 100 %
    # a run that fails at the sixth image ends the bar where it stopped
    (tiny / "thermal" / "view_05.exr").write_bytes(b"cut short")
    progress_bar.calls.clear()
    with pytest.raises(RuntimeError, match="view_05.exr"):
        blender.ops.thermal.add_projectors()
    _framed(progress_bar)
    assert progress_bar.updates() == [int(100 * k / 8) for k in range(1, 6)]


def test_write_report_shows_progress_per_stage(blender, tmp_path, progress_bar):
    _load(blender)
    _bake(blender)
    progress_bar.calls.clear()  # the bake's own bar (below)
    assert blender.ops.thermal.write_report(directory=str(tmp_path / "report")) == {"FINISHED"}
    _framed(progress_bar)
    assert progress_bar.updates() == [25, 50, 75, 100]  # inspection, textures, preview, deliverables
    assert (tmp_path / "report" / "report.json").is_file()
    progress_bar.calls.clear()  # refused before any stage: the bar still ends
    (tmp_path / "a_file").write_text("")
    with pytest.raises(RuntimeError, match="is a file"):
        blender.ops.thermal.write_report(directory=str(tmp_path / "a_file"))
    assert progress_bar.calls == [("begin", 0, 100), ("end",)]


def test_the_bake_shows_progress_per_view_blocking_and_modal(blender, progress_bar):
    from test_bake_scene_intact import _ModalDriver

    _load(blender)
    progress_bar.calls.clear()  # Add Thermal Projectors' bar
    _bake(blender)  # blocking: a script's call, and every headless one
    _framed(progress_bar)
    assert progress_bar.updates() == [int(100 * k / 8) for k in range(1, 9)]

    class Context:  # the panel's button path: what the modal steps tell the window and the panel
        def __init__(self, real, bar):
            self._real, self.window_manager, self.workspace = real, bar, bar

        def __getattr__(self, name):
            return getattr(self._real, name)

    bar, seen = _ProgressBar(), []
    driver = _ModalDriver(blender, Context(blender.context, bar))
    modal = driver.modal

    def step(context, event):  # the Bake panel's slider reads scene.thermal.progress while running
        state = modal(context, event)
        seen.append((blender.context.scene.thermal.running, round(blender.context.scene.thermal.progress, 6)))
        return state

    driver.modal = step
    assert driver.run() == {"FINISHED"}
    assert bar.updates() == list(range(1, 9))  # invoke begins it at (0, views)
    statuses = [call[1] for call in bar.calls if call[0] == "status"]
    assert [s.split(",")[0] for s in statuses[:-1]] == [f"Thermal bake: view {k}/8" for k in range(1, 9)]
    assert statuses[-1] is None and bar.calls[-1] == ("status", None) and ("end",) in bar.calls
    assert seen[:-1] == [(True, round(k / 8, 6)) for k in range(1, 9)]
    assert seen[-1][0] is False  # the job ended: the panel free again


def _click_pairs(bpy, proj, points):
    """Each point and its true pixel in the projector's image, clicked as the panel's buttons do."""
    from thermal_twin.thermal_addon.base.conventions import cam_from_world_of_blender

    truth = cam_from_world_of_blender(np.array(proj.matrix_world))
    pixels = proj.data.thermal.camera.to_camera().img_from_cam(truth.apply(np.asarray(points, float)))
    assert np.isfinite(pixels).all()
    bpy.context.view_layer.objects.active = proj
    for point, pixel in zip(points, pixels):
        assert bpy.ops.thermal.add_correspondence_point(location=tuple(point)) == {"FINISHED"}
        assert bpy.ops.thermal.pick_correspondence_pixel(pixel=tuple(pixel)) == {"FINISHED"}


def test_rig_and_focal_solves_refuse_a_line_of_points_and_move_nothing(blender, tmp_path):
    """Projector 0 has six good pairs (and was moved 30 cm off), projector 1 six on one edge of the
    cube: the rig and focal solves, which use every projector with pairs, refuse the line and leave
    every projector, camera and the survey file as they were."""
    from mathutils import Vector

    from thermal_twin.thermal_addon.scene.projectors import projectors

    survey = tiny_survey_copy(tmp_path)
    blender.ops.ed.undo_push(message="initial")
    blender.context.scene.thermal.survey_path = str(survey)
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    target = blender.context.active_object
    first, second = projectors(blender.context.scene)[:2]
    corners = np.array([target.matrix_world @ v.co for v in target.data.vertices])
    cam = np.array([first.matrix_world.inverted() @ Vector(p) for p in corners])  # Blender camera: -Z forward
    _click_pairs(blender, first, corners[cam[:, 2] < 0][:8])
    _click_pairs(blender, second, [(0.5, -0.5 + 0.2 * k, 1.0) for k in range(6)])
    first.matrix_world.translation.x += 0.3
    blender.context.view_layer.update()  # matrix_world as Blender evaluates it from the parent (float32)
    text = survey.read_text()
    for solve, kwargs in ((blender.ops.thermal.solve_thermal_rig, {"write": True}),
                          (blender.ops.thermal.refine_thermal_camera, {"refine_k1": False})):
        before = _whole_scene(blender)
        with pytest.raises(RuntimeError, match="one line"):
            solve(**kwargs)
        after = _whole_scene(blender)
        assert after == before, _differences(before, after)
    assert survey.read_text() == text


def _thermal_images(bpy):
    return {i.name: _pixels(i) for i in bpy.data.images if i.name.startswith("Thermal ")}


def test_undo_and_redo_keep_the_calibration_plot_the_c_texture_and_the_profile_chart(blender):
    """Each step that makes one of these images undone, then redone: every image of the add-on has
    its pixels back at every state, not a blank of the same size."""
    _load(blender)
    s = blender.context.scene.thermal
    s.probe_radius = 0.1
    _bake(blender)
    for x, y, z in PROBES:
        assert blender.ops.thermal.add_probe(location=(x, y, z), temperature_c=20 + 3 * x - 2 * y + 4 * z) == {
            "FINISHED"}
        blender.ops.ed.undo_push(message="Add Thermal Probe")
    states = [_thermal_images(blender)]
    for step, made in ((blender.ops.thermal.fit_radiometry, "Thermal Calibration Plot"),
                       (blender.ops.thermal.apply_radiometry, "Thermal Temperature C"),
                       (lambda: blender.ops.thermal.point_profile(location=(0.5, 0.0, 0.5)), "Thermal Point Profile")):
        assert made not in states[-1]
        assert step() == {"FINISHED"}
        blender.ops.ed.undo_push(message=made)  # each is an undo step of its own (UNDO in bl_options)
        states.append(_thermal_images(blender))
        assert made in states[-1] and np.isfinite(states[-1][made]).any() and np.nanmax(states[-1][made]) > 0

    def same(expected):
        now = _thermal_images(blender)
        assert sorted(now) == sorted(expected)
        for name, pixels in expected.items():
            assert np.array_equal(now[name], pixels, equal_nan=True), name

    for expected in states[-2::-1]:  # back to before the fit, one step at a time
        assert blender.ops.ed.undo() == {"FINISHED"}
        same(expected)
    for expected in states[1:]:
        assert blender.ops.ed.redo() == {"FINISHED"}
        same(expected)


def test_greyed_out_buttons_say_why(blender):
    """The reason a greyed-out button's tooltip gives (poll_message_set), at each state a user
    meets it: bpy puts that text in the error of a call whose poll fails."""
    ops = blender.ops.thermal

    def reason(op):
        assert not op.poll()
        with pytest.raises(RuntimeError) as err:
            op()
        return str(err.value).split(".poll() ", 1)[1]

    # an empty file
    assert reason(ops.bake_texture) == "Select the mesh to bake onto"
    assert reason(ops.write_report) == "Bake the active mesh first (Bake panel)"
    assert reason(ops.inspect_components) == "Bake the active mesh first (Bake panel)"
    assert reason(ops.point_profile) == "Select the baked mesh (or point twin) to profile"
    assert reason(ops.fit_radiometry) == "Select the baked mesh the probes touch"
    # the survey loaded, nothing baked yet
    _load(blender)
    assert ops.bake_texture.poll() and ops.point_profile.poll()  # a profile reads the views, baked or not
    assert reason(ops.write_report) == "Bake the active mesh first (Bake panel)"
    assert reason(ops.inspect_components) == "Bake the active mesh first (Bake panel)"
    assert reason(ops.fit_radiometry) == "A line needs at least 2 probes (Add Probe)"
    blender.context.scene.thermal.running = True
    assert reason(ops.bake_texture) == "A bake or survey job is running (Survey panel > Reset if it crashed)"
    blender.context.scene.thermal.running = False
    # baked: the report and the statistics are free, and the profile refuses no more
    _bake(blender)
    assert ops.write_report.poll() and ops.inspect_components.poll()
    target = blender.context.active_object
    blender.context.view_layer.objects.active = None
    assert reason(ops.bake_texture) == "Select the mesh to bake onto"
    blender.context.view_layer.objects.active = target
    assert ops.bake_texture.poll()


def test_add_thermal_projectors_names_the_images_it_left_out(blender, tiny, capsys):
    """A COLMAP image whose thermal image was deleted gets no projector, and the run says which
    (bpy prints an operator's WARNING to stdout); the bake then counts the projectors there are."""
    from thermal_twin.thermal_addon.scene.projectors import projectors

    (tiny / "thermal" / "view_03.exr").unlink()
    blender.context.scene.thermal.survey_path = str(tiny / "survey.toml")
    capsys.readouterr()
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    out = capsys.readouterr().out
    warnings = [line for line in out.splitlines() if line.startswith("Warning:")]
    assert len(warnings) == 1 and "view_03" in warnings[0] and "1 COLMAP image" in warnings[0], out
    assert "Added 7 thermal projectors" in out
    assert sorted(p.name for p in projectors(blender.context.scene)) == [
        f"Projector view_0{k}" for k in range(8) if k != 3]
    blender.context.scene.thermal.resolution = 64  # after the first run: it set the survey's [bake]
    _bake(blender)
    assert blender.context.scene.thermal.last_result.startswith("Baked 7 views")


def test_a_degrees_c_survey_baked_from_the_panel_is_c_in_the_report_the_statistics_and_the_legend(
        blender, tmp_path):
    """What `thermal bake` says of a survey in degrees C, the panel's bake says too: Write Report's
    report.json in C with the emissivity correction applied (from [components] and the air
    temperature), the statistics in C, and the legend drawn for C, pixel for pixel."""
    import json

    from thermal_twin.thermal_addon.scene.false_colour import scene_colormap
    from thermal_twin.thermal_addon.scene.twin_view import LEGEND, legend_image

    survey = tiny_survey_copy(tmp_path, extra="\n[radiometry]\nair_temperature_c = 5.0\n"
                                              "\n[components]\nemissivity = 0.9\n")
    blender.context.scene.thermal.survey_path = str(survey)
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    blender.context.scene.thermal.resolution = 64
    _bake(blender)
    report_dir = tmp_path / "report"
    assert blender.ops.thermal.write_report(directory=str(report_dir)) == {"FINISHED"}
    report = json.loads((report_dir / "report.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert report["units"] == "C"
    assert report["emissivity"]["applied"] is True and report["emissivity"]["texels_corrected"] > 0
    assert blender.ops.thermal.inspect_components() == {"FINISHED"}
    assert blender.context.scene.thermal.statistics_units == "C"
    mat = blender.data.materials["Thermal Review"]
    vmin, vmax = (mat.node_tree.nodes["Range"].inputs[k].default_value for k in ("From Min", "From Max"))
    image = blender.data.images[LEGEND]
    shown = _pixels(image).reshape(image.size[1], image.size[0], 4)[::-1, :, :3]  # top row first
    drawn = legend_image(vmin, vmax, "C", scene_colormap())
    assert shown.shape == drawn.shape
    assert np.abs(shown - drawn).max() <= 1.0 / 255 + 1e-6  # the packed PNG's 8 bits
    assert np.abs(shown - legend_image(vmin, vmax, "raw", scene_colormap())).max() > 0.5  # the label differs


def test_statistics_on_raw_values_say_raw_in_the_message_and_the_markers(blender, tmp_path, capsys):
    """Before the radiometric line, Component Statistics says the values are raw and its anomaly
    markers read raw; after Fit and Apply, the same in C."""
    rows = "".join(f"{x},{y},{z},{20 + 3 * x - 2 * y + 4 * z}\n" for x, y, z in PROBES)
    (tmp_path / "probes.csv").write_text("x,y,z,temperature_c\n" + rows)
    survey = tiny_survey_copy(tmp_path)
    survey.write_text(survey.read_text().replace('values = "celsius"', 'values = "raw"')
                      + '\n[radiometry]\nprobes = "probes.csv"\n')
    s = blender.context.scene.thermal
    s.survey_path = str(survey)
    assert blender.ops.thermal.add_projectors() == {"FINISHED"}
    s.resolution, s.probe_radius = 64, 0.1
    _bake(blender)
    for row in s.components:
        row.warm_c = row.cold_c = 0.2  # limits tight enough that the cube's sides give anomalies

    def markers():
        return [o.name for o in blender.data.objects if o.get("thermal_anomaly")]

    capsys.readouterr()
    assert blender.ops.thermal.inspect_components() == {"FINISHED"}
    assert "the values are raw, not degrees C" in capsys.readouterr().out
    assert s.statistics_units == "raw" and markers()
    assert all(" raw, " in name and " C, " not in name for name in markers()), markers()
    assert blender.ops.thermal.fit_radiometry() == {"FINISHED"}
    assert blender.ops.thermal.apply_radiometry() == {"FINISHED"}
    assert blender.ops.thermal.inspect_components() == {"FINISHED"}
    assert "raw" not in capsys.readouterr().out.splitlines()[-1]
    assert s.statistics_units == "C" and markers() and all(" C, " in name for name in markers()), markers()


def test_the_sparse_points_stay_out_of_the_reports_preview(blender, tmp_path):
    """Write Report's preview.png renders the twin alone: with the sparse points set to render
    (as a user may), it is the same picture as with the points deleted."""
    import cv2

    _load(blender)
    _bake(blender)
    points = [o for o in blender.data.objects if o.users_collection
              and o.users_collection[0].get("thermal_kind") == "Points"]
    assert points
    for o in points:
        o.hide_render = False
    assert blender.ops.thermal.write_report(directory=str(tmp_path / "with")) == {"FINISHED"}
    for o in points:
        blender.data.objects.remove(o)
    assert blender.ops.thermal.write_report(directory=str(tmp_path / "without")) == {"FINISHED"}
    with_points = cv2.imread(str(tmp_path / "with" / "preview.png"))
    without = cv2.imread(str(tmp_path / "without" / "preview.png"))
    assert with_points is not None and with_points.shape == without.shape
    assert np.array_equal(with_points, without)
    assert with_points.std() > 10  # a picture, not a blank
