"""Operators and panels, in-process: the UI front door runs the same library as the CLI.

Background mode never calls draw(); each panel's draw() runs here against a recording stand-in
layout that checks every property it shows exists and every operator it offers is registered.
"""

import numpy as np
import pytest
from conftest import ROOT

pytestmark = pytest.mark.blender
TINY = ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"


class RecordingLayout:
    def __init__(self, log):
        self.log = log

    def _child(self, *args, **kwargs):
        return RecordingLayout(self.log)

    row = column = box = split = column_flow = _child

    def label(self, text="", **kwargs):
        self.log.append(("label", text))

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name!r}"
        index = kwargs.get("index", -1)
        if index >= 0:
            assert index < len(getattr(data, name))
        self.log.append(("prop", name))

    def template_list(self, list_type, list_id, data, name, active_data, active_name, **kwargs):
        import bpy

        assert hasattr(bpy.types, list_type), f"UIList {list_type} is not registered"
        assert name in data.bl_rna.properties and active_name in active_data.bl_rna.properties
        self.log.append(("list", list_type))
        for i, item in enumerate(getattr(data, name)):  # draw the rows the way Blender would
            getattr(bpy.types, list_type).draw_item(None, None, self, data, item, 0, active_data, active_name, i)

    def operator(self, idname, **kwargs):
        import bpy

        category, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, category), name), f"operator {idname} is not registered"
        self.log.append(("operator", idname))

        class Props:
            def __setattr__(self, key, value):
                object.__setattr__(self, key, value)

        return Props()


def _draw(panel_cls, context):
    log = []
    panel_cls.draw(type("P", (), {"layout": RecordingLayout(log)})(), context)
    return log


def _load(bpy):
    bpy.context.scene.thermal.survey_path = str(TINY)
    assert bpy.ops.thermal.add_projectors() == {"FINISHED"}
    return bpy.context.active_object


def test_add_projectors_operator_builds_cameras_mesh_and_projectors(blender):
    from thermal_twin.thermal_addon.scene.projectors import projectors

    target = _load(blender)
    assert target.type == "MESH"
    lights = projectors(blender.context.scene)
    assert len(lights) == 8
    cams = [o for o in blender.data.objects if o.type == "CAMERA"]
    assert len(cams) == 8
    # each projector is parented to its COLMAP camera; with pairing = "colmap" they coincide
    for light in lights:
        assert light.parent is not None and light.parent.type == "CAMERA"
        assert np.allclose(np.array(light.matrix_world), np.array(light.parent.matrix_world), atol=1e-5)


def test_bake_operator_and_review(blender):
    target = _load(blender)
    settings = blender.context.scene.thermal
    settings.resolution = 128
    assert blender.ops.thermal.bake_texture() == {"FINISHED"}
    image = blender.data.images["Thermal Temperature"]
    assert image.size[0] == 128 and image.is_float
    px = np.empty(128 * 128 * 4, np.float32)
    image.pixels.foreach_get(px)
    values = px[0::4]
    finite = values[np.isfinite(values)]
    assert finite.size > 5000 and 5.0 < np.median(finite) < 30.0
    assert "Thermal Review" in target.modifiers
    assert settings.display_min < settings.display_max
    assert "Baked 8 views" in settings.last_result
    # a second bake, with the review modifier now on the target, gives the same texture
    assert blender.ops.thermal.bake_texture() == {"FINISHED"}
    again = np.empty_like(px)
    blender.data.images["Thermal Temperature"].pixels.foreach_get(again)
    assert np.array_equal(again, px, equal_nan=True)


def test_live_camera_edit_updates_the_projector(blender):
    from thermal_twin.thermal_addon.scene.projectors import MODEL_NODE, projectors

    _load(blender)
    light = projectors(blender.context.scene)[0]
    node = light.data.node_tree.nodes[MODEL_NODE]
    before = node.inputs["fx"].default_value
    light.data.thermal.camera.params[0] = before + 10.0  # fx
    assert node.inputs["fx"].default_value == pytest.approx(before + 10.0)
    light.data.thermal.camera.model = "SIMPLE_RADIAL"
    assert node.inputs["kind"].default_value == 0.0


def test_solo_and_display_controls(blender):
    from thermal_twin.thermal_addon.scene.projectors import RANGE_NODE, is_review, projectors

    _load(blender)
    lights = projectors(blender.context.scene)
    blender.context.view_layer.objects.active = lights[2]
    assert blender.ops.thermal.solo_projector(all_on=False) == {"FINISHED"}
    assert [o.hide_render for o in lights] == [i != 2 for i in range(8)]
    assert blender.ops.thermal.solo_projector(all_on=True) == {"FINISHED"}
    assert not any(o.hide_render for o in lights)
    settings = blender.context.scene.thermal
    settings.display_max = 33.0
    settings.projector_review = False
    nodes = lights[0].data.node_tree.nodes
    assert nodes[RANGE_NODE].inputs["From Max"].default_value == 33.0
    assert not is_review(lights[0].data)
    settings.projector_review = True
    assert is_review(lights[0].data)


def test_panels_draw_only_existing_properties_and_operators(blender):
    import thermal_twin.panels as panels

    target = _load(blender)
    blender.context.scene.thermal.resolution = 64
    blender.ops.thermal.bake_texture()
    assert blender.ops.thermal.inspect_components() == {"FINISHED"}
    context = blender.context
    drawn = {}
    for cls in [c for c in panels.classes if issubclass(c, blender.types.Panel)]:
        if hasattr(cls, "poll") and not cls.poll(context):
            blender.context.view_layer.objects.active = target
        drawn[cls.__name__] = _draw(cls, context)
    from thermal_twin.thermal_addon.scene.projectors import projectors

    blender.context.view_layer.objects.active = projectors(context.scene)[0]
    drawn["projector selected"] = _draw(panels.projectors.VIEW3D_PT_thermal_projectors, context)
    assert ("operator", "thermal.bake_texture") in drawn["VIEW3D_PT_thermal_bake"]
    components = drawn["VIEW3D_PT_thermal_components"]
    assert ("list", "THERMAL_UL_components") in components
    assert ("operator", "thermal.inspect_components") in components and ("prop", "emissivity") in components
    assert any(kind == "label" and text.startswith("Mean ") for kind, text in components)  # the statistics
    assert ("operator", "thermal.add_projectors") in drawn["VIEW3D_PT_thermal_survey"]
    assert ("operator", "thermal.place_in_crs") in drawn["VIEW3D_PT_thermal_survey"]
    assert ("operator", "thermal.write_ortho") in drawn["VIEW3D_PT_thermal_survey"]
    assert ("prop", "params") in drawn["projector selected"]
    assert ("prop", "From Max") not in drawn["VIEW3D_PT_thermal_review"]  # shown through default_value
    assert ("prop", "default_value") in drawn["VIEW3D_PT_thermal_review"]


def test_every_operator_has_label_tooltip_and_idname_prefix(addon):
    import thermal_twin.operators as operators

    for cls in operators.classes:
        assert cls.bl_idname.startswith("thermal."), cls
        assert cls.__name__.startswith("THERMAL_OT_")
        assert cls.bl_label and (cls.__doc__ or "").strip(), f"{cls.__name__} needs a label and a tooltip"


def test_probes_fit_apply_and_write_back(blender, tmp_path):
    import shutil
    import tomllib

    target = _load(blender)
    scene = blender.context.scene
    scene.thermal.resolution = 128
    scene.thermal.probe_radius = 0.1  # texels are about 3 cm here: a 10 cm disk averages several
    assert blender.ops.thermal.bake_texture() == {"FINISHED"}
    # probes on the cube faces the views see, reading the analytic truth 20 + 3x - 2y + 4z
    spots = [(0.5, -0.2, 0.6), (-0.2, -0.5, 0.4), (0.1, 0.2, 1.0), (-0.3, 0.1, 1.0), (0.5, 0.3, 0.2)]
    for x, y, z in spots:
        assert blender.ops.thermal.add_probe(location=(x, y, z), temperature_c=20 + 3 * x - 2 * y + 4 * z) == {
            "FINISHED"}
    assert len([o for o in blender.data.objects if o.get("thermal_probe") is not None]) == 5
    assert blender.ops.thermal.fit_radiometry() == {"FINISHED"}
    s = scene.thermal
    # the texture already holds degrees C, so the line is the identity
    assert s.slope == pytest.approx(1.0, abs=0.02) and s.intercept == pytest.approx(0.0, abs=0.4)
    assert s.fit_rmse_c < 0.1 and all(p.texels >= 3 for p in s.probes)
    assert "Thermal Calibration Plot" in blender.data.images
    assert blender.ops.thermal.apply_radiometry() == {"FINISHED"}
    assert "Thermal Temperature C" in blender.data.images and "Thermal Temperature" in blender.data.images
    survey = tmp_path / "survey.toml"
    shutil.copy(TINY, survey)
    s.survey_path = str(survey)
    assert blender.ops.thermal.write_radiometry() == {"FINISHED"}
    written = tomllib.loads(survey.read_text())
    assert written["radiometry"]["slope"] == pytest.approx(s.slope, rel=1e-6)
    assert written["bake"] == tomllib.loads(TINY.read_text())["bake"]  # the rest untouched
    assert blender.ops.thermal.remove_probe(index=0) == {"FINISHED"}
    assert len(s.probes) == 4
    _ = target


def test_survey_write_keeps_the_rest(tmp_path):
    from thermal_twin.thermal_addon.camera.models import Camera
    from thermal_twin.thermal_addon.survey.write import write_radiometric_line, write_thermal_camera

    path = tmp_path / "survey.toml"
    path.write_text('name = "x"  # keep me\n\n[thermal]\nimages = "t"\n\n[thermal.camera]\nmodel = "PINHOLE"\n'
                    "width = 1\nheight = 1\nparams = [1.0, 1.0, 0.5, 0.5]\n\n[bake]\nresolution = 512\n")
    write_thermal_camera(path, Camera("OPENCV", 640, 512, (500.0, 501.0, 320.5, 256.5, -0.1, 0.01, 0.0, 0.0)))
    write_radiometric_line(path, 0.04, -273.15)
    text = path.read_text()
    assert '# keep me' in text and "resolution = 512" in text
    import tomllib

    data = tomllib.loads(text)
    assert data["thermal"]["camera"]["model"] == "OPENCV" and data["thermal"]["camera"]["params"][2] == 320.5
    assert data["radiometry"] == {"slope": 0.04, "intercept": -273.15}


def test_correspondences_solve_the_pose_the_rig_and_the_focal_length(blender):
    """Clicked pairs (given as properties, as a click would set them) move a displaced projector back
    to its pose; the rig of the tiny survey (thermal = COLMAP cameras) comes out as the identity."""
    from thermal_twin.thermal_addon.base.conventions import cam_from_world_of_blender
    from thermal_twin.thermal_addon.scene.projectors import projectors

    target = _load(blender)
    proj = projectors(blender.context.scene)[0]
    truth = cam_from_world_of_blender(np.array(proj.matrix_world))
    camera = proj.data.thermal.camera.to_camera()
    verts = np.array([target.matrix_world @ v.co for v in target.data.vertices])
    cam_pts = truth.apply(verts)
    px = camera.img_from_cam(cam_pts)
    keep = (cam_pts[:, 2] > 0) & (px[:, 0] > 0) & (px[:, 0] < camera.width) & (px[:, 1] > 0) & (
        px[:, 1] < camera.height)
    assert keep.sum() >= 6
    blender.context.view_layer.objects.active = proj
    for point, pixel in zip(verts[keep], px[keep]):
        assert blender.ops.thermal.add_correspondence_point(location=tuple(point)) == {"FINISHED"}
        assert blender.ops.thermal.pick_correspondence_pixel(pixel=tuple(pixel)) == {"FINISHED"}
    assert all(c.has_pixel and c.has_point for c in blender.context.scene.thermal.correspondences)
    proj.matrix_world.translation.x += 0.3
    assert blender.ops.thermal.solve_thermal_pose() == {"FINISHED"}
    solved = cam_from_world_of_blender(np.array(proj.matrix_world))
    assert np.linalg.norm(solved.centre - truth.centre) < 1e-3
    assert np.allclose(solved.rotation, truth.rotation, atol=1e-4)
    with pytest.raises(RuntimeError, match="k1"):  # a PINHOLE camera has no k1
        blender.ops.thermal.refine_thermal_camera(refine_k1=True)
    assert blender.ops.thermal.refine_thermal_camera(refine_k1=False) == {"FINISHED"}
    assert proj.data.thermal.camera.to_camera().params[0] == pytest.approx(camera.params[0], rel=1e-4)
    assert blender.ops.thermal.solve_thermal_rig(write=False) == {"FINISHED"}
    for light in projectors(blender.context.scene):
        assert np.allclose(np.array(light.matrix_world), np.array(light.parent.matrix_world), atol=1e-3)


def test_tuned_rig_applies_to_all_projectors_and_is_written_to_the_survey(blender, tmp_path):
    import tomllib

    from thermal_twin.thermal_addon.scene.correspondences import rig_of
    from thermal_twin.thermal_addon.scene.projectors import projectors

    _load(blender)
    survey = tmp_path / "survey.toml"
    survey.write_text(TINY.read_text())
    blender.context.scene.thermal.survey_path = str(survey)
    lights = projectors(blender.context.scene)
    src = lights[0]
    src.location.x += 0.05  # tuned by hand against its RGB camera (5 cm)
    src.rotation_euler.z += np.radians(0.5)
    blender.context.view_layer.update()
    blender.context.view_layer.objects.active = src
    tuned = rig_of(src)
    assert np.linalg.norm(tuned.translation) == pytest.approx(0.05, abs=1e-4)
    assert blender.ops.thermal.apply_rig_to_all() == {"FINISHED"}
    blender.context.view_layer.update()
    for light in lights[1:]:
        rig = rig_of(light)
        assert np.allclose(rig.translation, tuned.translation, atol=1e-5)
        assert np.allclose(rig.rotation, tuned.rotation, atol=1e-5)
    assert blender.ops.thermal.write_camera_rig() == {"FINISHED"}
    data = tomllib.loads(survey.read_text())
    # Blender keeps matrices in float32: 1e-6 m is that precision, not a tolerance on the rig
    assert np.allclose(data["thermal"]["rig"]["translation"], tuned.translation, atol=1e-6)
    assert np.allclose(data["thermal"]["camera"]["params"], src.data.thermal.camera.to_camera().params)
    assert data["bake"]["resolution"] == tomllib.loads(TINY.read_text())["bake"]["resolution"]  # the rest kept


def test_bake_operator_with_the_projection_engine(blender):
    """The Bake panel's engine: the projection engine's texture equals the CameraLight one within
    0.002 C wherever both fused the same number of views (at occlusion edges one engine may see
    a texel from one view more: tests/test_projection_engine.py compares views one by one)."""
    _load(blender)
    settings = blender.context.scene.thermal
    settings.resolution = 128
    textures, counts = {}, {}
    for engine in ("cameralight", "projection"):
        settings.engine = engine
        assert blender.ops.thermal.bake_texture() == {"FINISHED"}
        for name, store in (("Thermal Temperature", textures), ("Thermal Views", counts)):
            px = np.empty(128 * 128 * 4, np.float32)
            blender.data.images[name].pixels.foreach_get(px)
            store[engine] = px[0::4].copy()
    a, b = textures["cameralight"], textures["projection"]
    same = np.isfinite(a) & np.isfinite(b) & (counts["cameralight"] == counts["projection"])
    assert same.sum() > 5000 and np.mean(np.isfinite(a) != np.isfinite(b)) < 0.01
    assert np.mean(counts["cameralight"] != counts["projection"]) < 0.02
    assert np.abs(a[same] - b[same]).max() <= 0.002
