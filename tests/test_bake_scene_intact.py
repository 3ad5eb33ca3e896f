"""A bake leaves the user's scene as it was (and a cancelled one too)."""

import numpy as np
import pytest
from conftest import ROOT

pytestmark = pytest.mark.blender


def _node_tree(tree):
    if tree is None:
        return None
    return (sorted((n.name, n.bl_idname) for n in tree.nodes),
            sorted((lk.from_node.name, lk.from_socket.identifier, lk.to_node.name, lk.to_socket.identifier)
                   for lk in tree.links))


def snapshot(bpy):
    scene = bpy.context.scene
    view_layer = bpy.context.view_layer
    view_layer.update()  # matrices as the depsgraph evaluates them, not as last assigned
    objects = {}
    for o in scene.objects:
        entry = {"hide_render": o.hide_render, "selected": o.select_get(), "matrix": [list(r) for r in o.matrix_world],
                 "modifiers": [m.name for m in o.modifiers]}
        if o.type == "MESH":
            entry["slots"] = [(s.link, s.material.name if s.material else None) for s in o.material_slots]
            entry["uv"] = ([uv.name for uv in o.data.uv_layers], o.data.uv_layers.active_index)
            uv = np.empty(len(o.data.loops) * 2, np.float32)
            if o.data.uv_layers:
                o.data.uv_layers.active.data.foreach_get("uv", uv)
            entry["uv_sum"] = float(uv.sum())
        objects[o.name] = entry
    cycles = scene.cycles
    return {
        "objects": objects,
        "active": view_layer.objects.active.name if view_layer.objects.active else None,
        "engine": scene.render.engine,
        "cycles": (cycles.samples, cycles.device, cycles.use_denoising, cycles.light_sampling_threshold,
                   cycles.max_bounces, cycles.sample_clamp_direct),
        "bake": (scene.render.bake.margin, scene.render.bake.use_pass_color, scene.render.bake.use_pass_indirect),
        "world": scene.world.name if scene.world else None,
        "materials": {m.name: _node_tree(m.node_tree) for m in bpy.data.materials},
        "images": sorted(i.name for i in bpy.data.images),
        "node_groups": sorted(g.name for g in bpy.data.node_groups),
    }


def _user_scene(bpy):
    from thermal_twin.thermal_addon.app import survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml")
    bpy.ops.wm.read_homefile(use_empty=True)
    scene_data = survey_scene.build_scene(survey, progress=None)
    scene = bpy.context.scene
    # what a user has: a world, a lamp of their own, their render settings, a selection
    scene.world = bpy.data.worlds.new("User World")
    lamp = bpy.data.objects.new("User Lamp", bpy.data.lights.new("User Lamp", "SUN"))
    scene.collection.objects.link(lamp)
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.cycles.samples = 77
    scene.cycles.use_denoising = True
    scene.render.bake.margin = 16
    lamp.select_set(True)
    bpy.context.view_layer.objects.active = lamp
    mat = scene_data.target.material_slots[0].material
    mat.node_tree.nodes.new("ShaderNodeRGB").name = "user node"
    return scene_data


def test_bake_restores_everything(blender):
    from thermal_twin.thermal_addon.app import bake_run

    scene_data = _user_scene(blender)
    before = snapshot(blender)
    result = bake_run.bake_survey(scene_data)
    assert len(result.views) == 8
    assert snapshot(blender) == before


def test_outputs_add_only_images_and_the_review(blender, tmp_path):
    from thermal_twin.thermal_addon.app import bake_run, twin_outputs

    scene_data = _user_scene(blender)
    before = snapshot(blender)
    result = bake_run.bake_survey(scene_data)
    twin_outputs.write_outputs(tmp_path, scene_data, result, "mean")
    after = snapshot(blender)
    assert set(after["images"]) - set(before["images"]) == {"Thermal Temperature", "Thermal Views"}
    assert set(after["materials"]) - set(before["materials"]) == {"Thermal Review"}
    assert set(after["node_groups"]) - set(before["node_groups"]) == {"Thermal Review Material"}
    target = scene_data.target.name
    assert after["objects"][target]["modifiers"] == before["objects"][target]["modifiers"] + ["Thermal Review"]
    for key in ("slots", "uv", "uv_sum"):
        assert after["objects"][target][key] == before["objects"][target][key]
    for name, tree in before["materials"].items():
        assert after["materials"][name] == tree
    for key in ("engine", "cycles", "bake", "world", "active"):
        assert after[key] == before[key]
    # removing the review modifier leaves the user's materials as they were
    from thermal_twin.thermal_addon.scene.review import remove_review

    remove_review(scene_data.target)
    assert snapshot(blender)["objects"][target]["modifiers"] == before["objects"][target]["modifiers"]


def test_cancelled_bake_leaves_the_scene_as_it_was(blender):
    from thermal_twin.thermal_addon.app import bake_run
    from thermal_twin.thermal_addon.base.errors import Cancelled

    scene_data = _user_scene(blender)
    before = snapshot(blender)
    calls = []

    def cancelled():
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(Cancelled, match="after 3 of 8"):
        bake_run.bake_survey(scene_data, cancelled=cancelled)
    assert snapshot(blender) == before


class _ModalDriver:
    """Drives THERMAL_OT_bake_texture's modal steps as Blender's event loop would (background mode
    has no event loop): the operator's own methods on a stand-in instance that records reports."""

    def __init__(self, bpy, context=None):
        from thermal_twin.operators.bake_texture import THERMAL_OT_bake_texture as op

        self.reports = []
        self._timer = None
        for name in ("_start", "_finish", "_end", "modal"):
            setattr(self, name, getattr(op, name).__get__(self))
        self.context = context or bpy.context  # a stand-in may record the window manager's calls

    def report(self, kind, message):
        self.reports.append((next(iter(kind)), message))

    def run(self):
        from types import SimpleNamespace

        self._start(self.context)
        self.context.scene.thermal.running = True  # what invoke() sets
        for _ in range(100):
            state = self.modal(self.context, SimpleNamespace(type="TIMER"))
            if state != {"RUNNING_MODAL"}:
                return state
        raise AssertionError("the modal bake never ended")


@pytest.mark.parametrize("where", ["during a view", "while showing the result"])
def test_modal_bake_failure_ends_the_job_and_reports(blender, monkeypatch, where):
    """Any exception in the modal bake ends the job (running off, timer and progress ended), is
    reported as an ERROR, and leaves the scene as it was."""
    from thermal_twin.thermal_addon.scene import bake, bake_result

    scene_data = _user_scene(blender)
    blender.context.view_layer.objects.active = scene_data.target
    # the survey's own 256 texels, not the panel's default 2048: the failure path is the same at any
    # size, and eight Cycles views at 2048^2 cost a minute here for nothing it asserts
    blender.context.scene.thermal.resolution = 256
    before = snapshot(blender)
    calls = []

    def explode(*args, **kwargs):
        calls.append(1)
        raise ValueError("injected failure")

    if where == "during a view":
        monkeypatch.setattr(bake, "decode_samples", explode)  # the bake decodes each view with it
    else:
        monkeypatch.setattr(bake_result, "apply_result", explode)
    driver = _ModalDriver(blender)
    assert driver.run() == {"CANCELLED"}
    assert calls, "the failure was not injected"
    assert blender.context.scene.thermal.running is False
    assert [kind for kind, _ in driver.reports] == ["ERROR"]
    assert "injected failure" in driver.reports[0][1]
    after = snapshot(blender)
    assert after == before
