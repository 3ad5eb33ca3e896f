"""Components in Blender: tagging (faces, materials, objects, OBJ groups, IFC), the report files,
the IFC round trip and emissivity in the pipeline."""

import base64
import json

import numpy as np
import pytest
from conftest import ROOT, tiny_survey_copy

pytestmark = pytest.mark.blender
FACADE = ROOT / "sample_scenes" / "facade"
TINY = ROOT / "sample_scenes" / "tiny" / "pinhole"


def _facade_mesh(bpy, split=False):
    from thermal_twin.thermal_addon.scene.mesh_import import import_mesh

    return import_mesh(FACADE / "mesh.obj", split=split)


def _ids_by_name(scene, obj):
    from thermal_twin.thermal_addon.scene.components import face_ids

    names = {row.id: row.name for row in scene.thermal.components}
    return np.array([names.get(i, "") for i in face_ids(obj.data)])


def test_tag_by_material_object_and_obj_groups_agree_with_blenders_own_split(blender):
    """Faces per OBJ group, counted by Blender's importer splitting the file by group, are the
    faces our tagging gives each component (by material and by OBJ group)."""
    split = _facade_mesh(blender, split=True)
    expected = {o.name.split(".")[0]: len(o.data.polygons) for o in split}
    blender.ops.wm.read_homefile(use_empty=True)  # the split import's materials would make "wall.001"
    scene = blender.context.scene
    (obj,) = _facade_mesh(blender)
    blender.context.view_layer.objects.active = obj
    obj.select_set(True)
    assert blender.ops.thermal.tag_by_material() == {"FINISHED"}
    by_material = _ids_by_name(scene, obj)
    assert {n: int((by_material == n).sum()) for n in expected} == expected
    scene.thermal.components.clear()
    obj.data.attributes.remove(obj.data.attributes["thermal_component"])
    assert blender.ops.thermal.tag_by_obj_groups() == {"FINISHED"}  # the file it came from
    assert np.array_equal(_ids_by_name(scene, obj), by_material)
    assert {row.type for row in scene.thermal.components} >= {"wall", "window", "door", "roof", "ground"}
    # by object: every face of the object is one component named after it
    assert blender.ops.thermal.tag_by_object() == {"FINISHED"}
    assert set(_ids_by_name(scene, obj)) == {obj.name}


def test_obj_groups_refuse_a_mesh_that_is_not_the_file(blender):
    (obj,) = _facade_mesh(blender)
    blender.context.view_layer.objects.active = obj
    with pytest.raises(RuntimeError, match="faces"):
        blender.ops.thermal.tag_by_obj_groups(filepath=str(TINY / "mesh.obj"))
    assert "thermal_component" not in obj.data.attributes


def test_assign_selected_faces_in_edit_mode(blender):
    (obj,) = _facade_mesh(blender)
    scene = blender.context.scene
    blender.context.view_layer.objects.active = obj
    assert blender.ops.thermal.add_component(name="render patch", type="wall") == {"FINISHED"}
    centres = np.empty(len(obj.data.polygons) * 3)
    obj.data.polygons.foreach_get("center", centres)
    chosen = centres.reshape(-1, 3)[:, 2] > 6.99  # the faces at the eaves
    obj.data.polygons.foreach_set("select", chosen)
    blender.ops.object.mode_set(mode="EDIT")
    assert blender.ops.thermal.assign_faces() == {"FINISHED"}
    assert obj.mode == "EDIT"
    blender.ops.object.mode_set(mode="OBJECT")
    ids = _ids_by_name(scene, obj)
    assert np.array_equal(ids == "render patch", chosen) and chosen.sum() > 0
    # removing the component untags its faces
    assert blender.ops.thermal.remove_component() == {"FINISHED"}
    assert (_ids_by_name(scene, obj) == "").all()


def _facade_ifc(path, bpy, mesh=FACADE / "mesh.obj"):
    """An IFC4 of a sample mesh built here with ifcopenshell's API: one element per OBJ group."""
    import ifcopenshell.api

    from thermal_twin.thermal_addon.scene.mesh_arrays import world_triangles
    from thermal_twin.thermal_addon.scene.mesh_import import import_mesh

    classes = {"wall": "IfcWall", "door": "IfcDoor", "roof": "IfcRoof", "balcony": "IfcSlab", "ground": "IfcSlab",
               "cube": "IfcBuildingElementProxy"}
    run = ifcopenshell.api.run
    model = run("project.create_file", version="IFC4")
    project = run("root.create_entity", model, ifc_class="IfcProject", name="Facade")
    run("unit.assign_unit", model)
    ctx = run("context.add_context", model, context_type="Model")
    body = run("context.add_context", model, context_type="Model", context_identifier="Body",
               target_view="MODEL_VIEW", parent=ctx)
    site = run("root.create_entity", model, ifc_class="IfcSite", name="Site")
    run("aggregate.assign_object", model, products=[site], relating_object=project)
    guids = {}
    for obj in import_mesh(mesh, split=True):
        name = obj.name.split(".")[0]
        verts, tris = world_triangles(obj)
        el = run("root.create_entity", model, ifc_class=classes.get(name, "IfcWindow"), name=name)
        rep = run("geometry.add_mesh_representation", model, context=body, vertices=[verts.tolist()],
                  faces=[tris.tolist()])
        run("geometry.assign_representation", model, product=el, representation=rep)
        run("spatial.assign_container", model, products=[el], relating_structure=site)
        guids[name] = el.GlobalId
    model.write(str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    return guids


def test_tag_from_ifc_matches_the_groups_and_keeps_globalids(blender, tmp_path):
    guids = _facade_ifc(tmp_path / "facade.ifc", blender)
    scene = blender.context.scene
    (obj,) = _facade_mesh(blender)
    blender.context.view_layer.objects.active = obj
    assert blender.ops.thermal.tag_from_ifc(filepath=str(tmp_path / "facade.ifc")) == {"FINISHED"}
    tagged = _ids_by_name(scene, obj)
    slot = np.empty(len(obj.data.polygons), np.int32)
    obj.data.polygons.foreach_get("material_index", slot)
    by_material = np.array([obj.material_slots[i].material.name for i in slot])
    assert np.array_equal(np.char.partition(tagged.astype(str), ".")[:, 0], by_material)
    rows = {r.name.split(".")[0]: r for r in scene.thermal.components}
    assert {n: rows[n].ifc_guid for n in guids} == guids
    assert rows["door"].type == "door" and rows["wall"].ifc_class == "IfcWall"
    ifc_objects = [o for o in scene.objects if o.get("ifc_guid")]
    assert len(ifc_objects) == len(guids) and all(o.hide_render for o in ifc_objects)


def test_ifc_import_refuses_a_broken_file(blender, tmp_path):
    (obj,) = _facade_mesh(blender)
    blender.context.view_layer.objects.active = obj
    bad = tmp_path / "broken.ifc"
    bad.write_text("ISO-10303-21;\nHEADER;\nnot an ifc\n")
    before = set(blender.data.objects)
    with pytest.raises(RuntimeError, match="broken.ifc"):
        blender.ops.thermal.tag_from_ifc(filepath=str(bad))
    assert set(blender.data.objects) == before and not blender.context.scene.thermal.components




def _bake_cli(survey, out, *flags):
    from thermal_twin.thermal_addon.app.cli import main

    return main(["bake", str(survey), "--out", str(out), *flags])


def test_emissivity_is_applied_per_component(blender, tmp_path):
    from thermal_twin.thermal_addon.io.outputs import read_exr
    from thermal_twin.thermal_addon.radiometry.probe_fit import emissivity_correct

    survey = tiny_survey_copy(tmp_path, '\n[components]\nemissivity = 0.9\nreflected_c = -10.0\n'
                                    '[components.ground]\nemissivity = 1.0\n')
    assert _bake_cli(survey, tmp_path / "out") == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    apparent = read_exr(tmp_path / "out" / "apparent.exr")
    corrected = read_exr(tmp_path / "out" / "temperature.exr")
    assert report["emissivity"]["applied"]
    changed = np.isfinite(apparent) & (np.abs(corrected - apparent) > 1e-4)
    same = np.isfinite(apparent) & ~changed
    assert changed.sum() > 1000 and same.sum() > 1000  # the cube corrected, the ground (e = 1) not
    assert np.allclose(corrected[changed], emissivity_correct(apparent[changed], 0.9, -10.0), atol=1e-3)
    cube = report["components"]["cube"]
    assert cube["mean_c"] > np.nanmean(apparent[changed])  # e < 1 with a colder background reads low


def test_unknown_component_table_in_the_survey_names_it(blender, tmp_path):
    from thermal_twin.thermal_addon.app.cli import main

    survey = tiny_survey_copy(tmp_path, '\n[components.chimney]\nemissivity = 0.9\n')
    assert main(["bake", str(survey), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def tiny_twin(addon, tmp_path_factory):
    """The tiny survey baked by the CLI (with a survey date)."""
    tmp = tmp_path_factory.mktemp("tiny_twin")
    survey = tiny_survey_copy(tmp, top='date = "2026-11-30"\n')
    assert _bake_cli(survey, tmp / "out") == 0
    return survey, tmp / "out"


def test_report_files_ifc_round_trip_and_glb(blender, tiny_twin):
    """The CLI's report: components.csv and report.json agree, report.html embeds its plots, the IFC
    opens in ifcopenshell with the values of the report, the GLB wears the false colours."""
    import csv

    import cv2
    import trimesh

    from thermal_twin.thermal_addon.io.colormaps import false_colour
    from thermal_twin.thermal_addon.report.ifc import PSET, read_psets

    _, out = tiny_twin
    report = json.loads((out / "report.json").read_text())
    schema = (ROOT / "docs" / "report.md").read_text()
    documented = lambda key: f"`{key}`" in schema or f"`{key}," in schema or f" {key}`" in schema  # noqa: E731
    assert [k for k in report if not documented(k)] == []
    seen_component = next(st for st in report["components"].values() if "mean_c" in st)
    assert [k for k in seen_component if not documented(k)] == []
    assert [k for a in report["anomalies"] for k in a if not documented(k)] == []
    assert report["survey_date"] == "2026-11-30"
    assert set(report["files"]) == {"components.csv", "report.html", "twin.glb", "inspection.ifc", "projectors"}
    rows = list(csv.DictReader(open(out / "components.csv")))
    assert {r["component"] for r in rows} == set(report["components"])
    for r in rows:
        assert float(r["mean_c"]) == pytest.approx(report["components"][r["component"]]["mean_c"], rel=1e-5)
    html = (out / "report.html").read_text()
    images = [cv2.imdecode(np.frombuffer(base64.b64decode(chunk.split('"')[0]), np.uint8),
                           cv2.IMREAD_COLOR) for chunk in html.split("data:image/png;base64,")[1:]]
    charts = html.count('<svg class="chart"')  # the plots are inline SVG
    assert len(images) + charts >= 3 and all(im is not None and im.shape[0] > 100 for im in images)
    assert "<table>" in html and "cube" in html and "http" not in html.split("</style>")[1]  # self-contained
    # IFC: one proxy per component, the property set equal to the report
    psets = read_psets(out / "inspection.ifc")
    by_name = {name: values for name, values in psets.values()}
    assert set(by_name) == set(report["components"]) - {"untagged"}
    for name, values in by_name.items():
        st = report["components"][name]
        assert values["MeanTemperature"] == pytest.approx(st["mean_c"])
        assert values["MaxTemperature"] == pytest.approx(st["max_c"])
        assert values["P95Temperature"] == pytest.approx(st["p95_c"])
        assert values["ObservedFraction"] == pytest.approx(st["observed_fraction"])
        assert values["AnomalyCount"] == sum(a["component"] == name for a in report["anomalies"])
        assert values["SurveyDate"] == "2026-11-30"
    import ifcopenshell
    import ifcopenshell.util.element

    model = ifcopenshell.open(str(out / "inspection.ifc"))
    assert len(model.by_type("IfcBuildingElementProxy")) == len(by_name)
    assert all(PSET in ifcopenshell.util.element.get_psets(e) for e in model.by_type("IfcBuildingElementProxy"))
    # GLB: the mesh with a texture whose colours are the false colours of the temperature texture
    glb = trimesh.load(out / "twin.glb", force="scene")
    (mesh,) = glb.geometry.values()
    tex = np.asarray(mesh.visual.material.emissiveTexture or mesh.visual.material.baseColorTexture)
    from thermal_twin.thermal_addon.io.outputs import read_exr

    temp = read_exr(out / "temperature.exr")
    vmin, vmax = report["value_range_2_98"]
    expect = np.round(false_colour(temp, vmin, vmax) * 255)[::-1]  # PNG rows run top-down
    seen = np.isfinite(temp[::-1])
    assert tex.shape[:2] == temp.shape
    assert np.abs(tex[..., :3][seen].astype(float) - expect[seen]).max() <= 1.0
    assert (tex[..., :3][~seen] == 128).all()  # no view saw it: mid grey


def test_ifc_copy_of_the_source_with_property_sets(blender, tmp_path):
    """Components tagged from an IFC: the written IFC is that file with Pset_ThermalInspection on
    each element (GlobalIds kept), and reopens with the values intact."""
    from thermal_twin.thermal_addon.report.ifc import read_psets
    from thermal_twin.thermal_addon.scene.deliverables import write_inspection_ifc

    guids = _facade_ifc(tmp_path / "facade.ifc", blender)
    (obj,) = _facade_mesh(blender)
    blender.context.view_layer.objects.active = obj
    assert blender.ops.thermal.tag_from_ifc(filepath=str(tmp_path / "facade.ifc")) == {"FINISHED"}
    rows = list(blender.context.scene.thermal.components)
    stats = {r.name: {"mean_c": 10.0 + k, "min_c": 5.0 + k, "max_c": 20.0 + k, "p95_c": 18.0 + k,
                      "observed_fraction": 0.5} for k, r in enumerate(rows)}
    anomalies = [{"component": rows[0].name, "area_m2": 0.25}, {"component": rows[0].name, "area_m2": 0.5}]
    report = {"components": stats, "anomalies": anomalies, "survey_date": "2026-12-01", "name": "facade"}
    what = write_inspection_ifc(tmp_path / "inspected.ifc", obj, report)
    assert what.startswith("copy of facade.ifc")
    psets = read_psets(tmp_path / "inspected.ifc")
    assert set(psets) == set(guids.values())
    for k, r in enumerate(rows):
        name, values = psets[r.ifc_guid]
        assert name == r.name.split(".")[0]
        assert values["MeanTemperature"] == 10.0 + k and values["P95Temperature"] == 18.0 + k
        assert values["AnomalyCount"] == (2 if k == 0 else 0)
    assert psets[rows[0].ifc_guid][1]["AnomalyArea"] == pytest.approx(0.75)
    # the source file is untouched
    assert not read_psets(tmp_path / "facade.ifc")


def test_report_and_export_commands_on_a_baked_twin(blender, tiny_twin, tmp_path):
    """`report` re-inspects the saved twin (here with tighter thresholds from a survey) without baking;
    `export` writes one deliverable; a folder without a twin is bad input (exit 2)."""
    from thermal_twin.thermal_addon.app.cli import main
    from thermal_twin.thermal_addon.report.ifc import read_psets

    survey, out = tiny_twin
    first = json.loads((out / "report.json").read_text())
    tight = tmp_path / "tight.toml"
    tight.write_text(survey.read_text() + "\n[components]\nwarm_delta_c = 0.2\ncold_delta_c = 0.2\n"
                                            "min_anomaly_area_m2 = 0.0\n")
    assert main(["report", str(out), "--survey", str(tight), "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "report.json").read_text())
    assert set(again["components"]) == set(first["components"])
    for name, st in first["components"].items():  # the same texture, the same statistics
        if "mean_c" in st:
            assert again["components"][name]["mean_c"] == pytest.approx(st["mean_c"], abs=1e-4)
    assert len(again["anomalies"]) > len(first["anomalies"])
    assert (tmp_path / "again" / "report.html").is_file() and (tmp_path / "again" / "inspection.ifc").is_file()
    assert main(["export", str(out), "--format", "ifc", "--out", str(tmp_path / "x.ifc")]) == 0
    assert {n for n, _ in read_psets(tmp_path / "x.ifc").values()} == set(first["components"]) - {"untagged"}
    assert main(["export", str(out), "--format", "glb", "--out", str(tmp_path / "x.glb")]) == 0
    assert (tmp_path / "x.glb").read_bytes()[:4] == b"glTF"
    assert main(["export", str(out), "--format", "csv", "--out", str(tmp_path / "x.csv")]) == 0
    assert main(["report", str(tmp_path)]) == 2
    assert main(["export", str(tmp_path), "--format", "csv", "--out", str(tmp_path / "y.csv")]) == 2


def test_survey_components_from_ifc_end_to_end(blender, tmp_path):
    """[components] source = "ifc": the bake tags the mesh from the IFC, the statistics are per
    element, and inspection.ifc is the source file with Pset_ThermalInspection on each element."""
    from thermal_twin.thermal_addon.report.ifc import read_psets

    guids = _facade_ifc(tmp_path / "tiny.ifc", blender, TINY / "mesh.obj")
    ifc = (tmp_path / "tiny.ifc").as_posix()
    survey = tiny_survey_copy(tmp_path, f'\n[components]\nsource = "ifc"\nifc = "{ifc}"\n')
    assert _bake_cli(survey, tmp_path / "out") == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["files"]["inspection.ifc"].startswith("copy of tiny.ifc")
    assert {c["name"] for c in report["component_table"]} == set(guids)
    assert {c["ifc_guid"] for c in report["component_table"]} == set(guids.values())
    psets = read_psets(tmp_path / "out" / "inspection.ifc")
    assert set(psets) == set(guids.values())
    for name, values in psets.values():
        assert values["MeanTemperature"] == pytest.approx(report["components"][name]["mean_c"])
