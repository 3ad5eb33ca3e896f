"""`thermal init`: from a folder of real DJI thermal images, with nothing else, to a survey that
check accepts and that bakes; and the folders it must refuse."""

import json
import re
import tomllib

import cv2
import numpy as np
import pytest
from conftest import dataset, dji_frames, dji_model_of

from thermal_twin.thermal_addon.app.cli import main


def _images(folder, n, step=1):
    """The flight's first n R-JPEGs (one leg), or with step every step-th (across its legs)."""
    return dji_frames(folder, n, step)


@pytest.mark.blender
def test_init_and_bake_from_real_dji_images_alone(tmp_path, capsys):
    """The command a user runs, in a process of its own, from nothing but the images."""
    import os
    import subprocess
    import sys

    from conftest import ROOT

    images = _images(tmp_path / "flight" / "images", 12)
    out = tmp_path / "survey"
    run = subprocess.run([sys.executable, "-m", "thermal_addon", "init", str(images), "--out", str(out), "--bake",
                          "--json"], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                         text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    summary = json.loads(run.stdout)
    survey = out / "survey.toml"
    text = survey.read_text()
    data = tomllib.loads(text)
    assert data["name"] == "flight" and data["date"] == "2025-01-17"
    assert data["thermal"]["pairing"] == "colmap" and data["thermal"]["format"] == "dji_rjpeg"
    assert "nadir (mapping) flight" in text and "SfM registered" in text
    assert data["thermal"]["values"] == "celsius" and "DJI's conversion" in text
    assert summary["ok"] and summary["bake_command"].startswith("thermal bake ")
    assert main(["check", str(survey)]) == 0
    # the twin: degrees C on the terrain, most of its surface seen (the terrain spans the
    # flight's sparse points; its rim lies outside the 12 footprints)
    report = json.loads((out / "twin" / "report.json").read_text())
    assert report["coverage"]["fraction_seen"] > 0.8
    temperature = cv2.imread(str(out / "twin" / "temperature.exr"), cv2.IMREAD_UNCHANGED)
    finite = temperature[np.isfinite(temperature)]
    assert finite.size == report["coverage"]["texels_seen"]
    # dji-thermal-cli reads these 12 files at medians of 17.3 to 20.4 C and 99th percentiles below 35 C
    assert 15 < np.median(finite) < 22 and np.percentile(finite, 99) < 36
    assert len(report["views"]["used"]) == 12 and report["radiometry"]["unit"] == "C"
    # init's defaults for a real flight: texels of about one ground pixel; these 12 shots are one
    # straight leg, whose GPS cannot fix the roll about it: not georeferenced, and init says why
    assert data["bake"]["resolution"] == "auto" and 1 / 1.5 < report["texels"]["texel_over_footprint"] < 1.5
    assert "georeference" not in data and "georeference" not in report and "along one line" in text


def test_init_refuses_what_it_cannot_use(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["init", str(empty), "--out", str(tmp_path / "a")]) == 2
    assert "no images" in capsys.readouterr().err
    rgb = tmp_path / "rgb"
    rgb.mkdir()
    for k in range(3):
        cv2.imwrite(str(rgb / f"DJI_{k:04d}_W.JPG"), np.full((64, 80, 3), 40 * k, np.uint8))
    assert main(["init", str(rgb), "--out", str(tmp_path / "b")]) == 2
    assert "no thermal images" in capsys.readouterr().err
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "survey.toml").write_text("# mine\n")
    assert main(["init", str(rgb), "--out", str(tmp_path / "c")]) == 2
    assert "already here" in capsys.readouterr().err
    assert (tmp_path / "c" / "survey.toml").read_text() == "# mine\n"  # never overwritten without --force
    assert main(["init", str(rgb), "--out", str(tmp_path / "d"), "--colmap", str(tmp_path / "nowhere")]) == 2
    assert "--colmap" in capsys.readouterr().err


def test_inventory_finds_the_rgb_twins_and_the_metadata(tmp_path):
    from thermal_twin.thermal_addon.survey.init import inventory

    images = _images(tmp_path / "pairs", 4)
    for p in sorted(images.glob("*_T.JPG"))[:3]:
        cv2.imwrite(str(p.with_name(p.stem[:-2] + "_W.JPG")), np.full((48, 64, 3), 90, np.uint8))
    inv = inventory(images)
    assert inv.kind == "dji_rjpeg" and len(inv.thermal) == 4 and len(inv.visible) == 3
    assert inv.size == (640, 512) and inv.cameras == ["DJI MAVIC2-ENTERPRISE-ADVANCED"]
    assert inv.with_gps == 4 and inv.nadir_flight and inv.first.startswith("2025:01:17")


@pytest.mark.blender
def test_new_survey_from_images_operator_adds_the_projectors(blender, tmp_path):
    images = _images(tmp_path / "flight" / "images", 12)
    out = tmp_path / "twin_survey"
    assert blender.ops.thermal.new_survey_from_images(directory=str(images), out=str(out)) == {"FINISHED"}
    settings = blender.context.scene.thermal
    assert settings.survey_path == str(out / "survey.toml") and (out / "survey.toml").is_file()
    projectors = [o for o in blender.data.objects if o.type == "LIGHT" and o.data.thermal.is_projector]
    cameras = [o for o in blender.data.objects if o.type == "CAMERA"]
    assert len(projectors) == 12 and len(cameras) == 12
    assert all(p.parent in cameras for p in projectors)
    # a second run into the same folder is refused (the survey may have been edited), the scene unchanged
    before = sorted(o.name for o in blender.data.objects)
    with pytest.raises(RuntimeError, match="already here"):
        blender.ops.thermal.new_survey_from_images(directory=str(images), out=str(out))
    assert sorted(o.name for o in blender.data.objects) == before


class _Stub:
    def __init__(self, **kw):
        self.__dict__.update(kw)


@pytest.mark.blender
def test_new_survey_modal_job_stops_on_esc_and_leaves_nothing(blender, tmp_path):
    """The UI path: the SfM runs in a thread under a modal timer; Esc stops it after the current
    stage, the scene gets nothing and the panel is free again."""
    import time
    from types import SimpleNamespace

    from thermal_twin.operators.new_survey import THERMAL_OT_new_survey_from_images as op

    images = _images(tmp_path / "flight" / "images", 6)
    reports = []
    stub = _Stub(directory=str(images), out=str(tmp_path / "s"), overwrite=False, _timer=None,
                 report=lambda kind, text: reports.append((next(iter(kind)), text)))
    for name in ("_request", "_finish", "_start", "modal", "_end"):
        setattr(stub, name, getattr(op, name).__get__(stub))
    wm = _Stub(event_timer_add=lambda *a, **k: "timer", event_timer_remove=lambda t: None,
               modal_handler_add=lambda o: None, progress_begin=lambda a, b: None, progress_update=lambda v: None,
               progress_end=lambda: None)
    context = _Stub(scene=blender.context.scene, window=None, window_manager=wm,
                    workspace=_Stub(status_text_set=lambda text: None), view_layer=blender.context.view_layer)
    objects_before = len(blender.data.objects)
    assert stub._start(context) == {"RUNNING_MODAL"} and blender.context.scene.thermal.running
    assert stub.modal(context, SimpleNamespace(type="ESC")) == {"RUNNING_MODAL"}
    for _ in range(600):
        state = stub.modal(context, SimpleNamespace(type="TIMER"))
        if state != {"RUNNING_MODAL"}:
            break
        time.sleep(0.1)
    assert state == {"CANCELLED"} and reports[-1][0] == "WARNING" and "stopped" in reports[-1][1]
    assert not blender.context.scene.thermal.running
    assert len(blender.data.objects) == objects_before and not (tmp_path / "s" / "survey.toml").exists()


def test_init_defaults_for_a_real_flight(tmp_path):
    """A DJI flight (uncooled core, EXIF times and GPS) gets harmonise = "shading", the flight
    georeferenced from its GPS, the projection engine and texels of one ground pixel; float frames
    without EXIF get none of the flight's choices."""
    import tomllib

    from thermal_twin.thermal_addon.geo.reconstruct import terrain_from_model
    from thermal_twin.thermal_addon.survey.init import plan_survey, survey_text
    from thermal_twin.thermal_addon.survey.schema import load_survey

    sparse = dataset("dji_m2ea_nadir", "colmap_sparse")
    terrain_from_model(sparse, tmp_path / "terrain.obj")
    images = _images(tmp_path / "flight" / "images", 6, step=6)  # across the flight's legs
    out = tmp_path / "dji"
    out.mkdir()
    plan = plan_survey(images, out, colmap=sparse, mesh=tmp_path / "terrain.obj")
    text = survey_text(plan, out)
    (out / "survey.toml").write_text(text)
    data = tomllib.loads(text)
    assert data["thermal"]["harmonise"] == "shading" and "uncooled" in text
    assert data["georeference"] == {"crs": "auto-utm", "gps": "exif"}
    assert data["bake"]["engine"] == "projection" and "Cycles reference" in text
    assert data["bake"]["resolution"] == "auto"
    survey = load_survey(out / "survey.toml")
    assert survey.harmonise == "shading" and survey.bake.resolution == "auto"
    assert survey.georeference["crs"] == "auto-utm" and survey.georeference["gps"] == "exif"
    floats = tmp_path / "floats"
    floats.mkdir()
    for k in range(3):
        np.save(floats / f"f{k}.npy", np.full((8, 8), 20.0 + k, np.float32))
    plain = tomllib.loads(survey_text(plan_survey(floats, tmp_path / "f", colmap=sparse,
                                                  mesh=tmp_path / "terrain.obj"), tmp_path / "f"))
    assert "harmonise" not in plain["thermal"] and "georeference" not in plain
    # four shots of one straight leg: their GPS cannot fix the roll about it, so no [georeference]
    leg = plan_survey(_images(tmp_path / "leg" / "images", 4), tmp_path / "leg_out", colmap=sparse,
                      mesh=tmp_path / "terrain.obj")
    assert not leg.georeference and any("along one line" in note for note in leg.notes)
    assert "georeference" not in tomllib.loads(survey_text(leg, tmp_path / "leg_out"))


def test_init_meshes_a_nadir_flight_densely(tmp_path):
    """Without --mesh a nadir flight's mesh is the dense surface (geo/dsm.py), its sparse terrain
    kept beside it as the prior; --surface sparse keeps the terrain; frames without a gimbal pitch
    (not known to be nadir) get the terrain; --surface with --mesh is refused."""
    import tomllib

    import trimesh
    from scipy.interpolate import LinearNDInterpolator

    from thermal_twin.thermal_addon.app.init_run import plan_init
    from thermal_twin.thermal_addon.app.requests import InitRequest
    from thermal_twin.thermal_addon.base.errors import InputError
    from thermal_twin.thermal_addon.survey.init import plan_survey, survey_text

    images = _images(tmp_path / "flight" / "images", 4)  # four shots in a row: 5 stereo pairs
    sparse = dji_model_of(images, tmp_path / "model")
    out = tmp_path / "dense"
    out.mkdir()
    plan = plan_survey(images, out, colmap=sparse)
    assert plan.surface == "dense" and plan.mesh == out / "dsm.obj" and (out / "terrain.obj").is_file()
    data = tomllib.loads(text := survey_text(plan, out))
    assert data["reconstruction"]["mesh"] == "dsm.obj" and "dense surface (DSM) from the thermal frames" in text
    note = next(n for n in plan.notes if n.startswith("mesh: a dense surface"))
    assert "5 stereo pairs" in note
    lines = (out / "dsm.obj").read_text().splitlines()
    vertices = np.array(" ".join(line[2:] for line in lines if line.startswith("v ")).split(), float).reshape(-1, 3)
    assert sum(line.startswith("f ") for line in lines) > 1.9 * len(vertices)  # two faces a vertex
    terrain = trimesh.load(out / "terrain.obj", process=False)
    # the same ground (the DSM spans the terrain's footprint, a vertex per ground pixel) ...
    assert np.allclose(vertices.min(axis=0)[:2], terrain.vertices.min(axis=0)[:2], atol=0.05)
    assert np.allclose(vertices.max(axis=0)[:2], terrain.vertices.max(axis=0)[:2], atol=0.05)
    assert len(vertices) > 50 * len(terrain.vertices)
    # ... and not the terrain: the four frames' crowns and rows stand out of it
    centre = terrain.vertices.mean(axis=0)
    axes = np.linalg.svd(terrain.vertices - centre, full_matrices=False)[2]  # the ground's plane, its normal last
    ground, sample = (terrain.vertices - centre) @ axes.T, (vertices[::97] - centre) @ axes.T
    gap = np.abs(LinearNDInterpolator(ground[:, :2], ground[:, 2])(sample[:, :2]) - sample[:, 2])
    gap = gap[np.isfinite(gap)]
    # where pairs agree the DSM is the frames' own (the note's share of matched cells), elsewhere
    # exactly the terrain
    matched = float(re.search(r"(\d+)% of its cells matched", note).group(1)) / 100
    off = gap > 1e-4
    assert 0.8 < matched <= 1 and off.mean() == pytest.approx(matched, abs=0.03)  # measured 0.94, 0.925
    assert np.median(gap[off]) > 0.01, np.median(gap[off])  # measured 0.023: 2.9 ground pixels of 0.0078
    sparse_plan = plan_survey(images, tmp_path / "sparse", colmap=sparse, surface="sparse")
    assert sparse_plan.surface == "sparse" and sparse_plan.mesh.name == "terrain.obj"
    assert "2.5D terrain" in survey_text(sparse_plan, tmp_path / "sparse")
    floats = tmp_path / "floats"
    floats.mkdir()
    for k in range(3):
        np.save(floats / f"f{k}.npy", np.full((8, 8), 20.0 + k, np.float32))
    assert plan_survey(floats, tmp_path / "f", colmap=sparse).surface == "sparse"
    with pytest.raises(InputError, match="not both"):
        plan_init(InitRequest(images, tmp_path / "both", colmap=sparse, mesh=out / "terrain.obj", surface="dense"))
