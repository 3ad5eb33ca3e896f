"""The inspection report of the scene as it is (Components panel): the same files as the CLI's."""

from __future__ import annotations

import json
import time
from pathlib import Path

import bpy
import numpy as np

from ..io import outputs
from . import georeference
from .bake_result import VIEWS_IMAGE
from .deliverables import inspection_report, survey_date, write_deliverables
from .inspect_scene import inspect_scene
from .projectors import projectors
from .review import preview_image
from .surface_sampling import image_values


def _radiometry(settings) -> dict:
    if not settings.has_fit:
        return {"source": "none in this scene"}
    probes = [{"xyz": list(p.location), "temperature_c": p.temperature_c, "raw": p.raw, "texels": p.texels}
              for p in settings.probes]
    return {"source": "probes", "unit": "C", "slope": settings.slope, "intercept": settings.intercept,
            "r2": settings.fit_r2, "rmse_c": settings.fit_rmse_c, "loo_rmse_c": settings.fit_loo_rmse_c,
            "residuals_c": [p.residual_c for p in settings.probes if np.isfinite(p.raw)], "probe_readings": probes}


def write_scene_report(scene, target, out, keep: dict | None = None, progress=None) -> dict:
    """report.json, components.csv, report.html, preview.png, temperature.exr, views.exr, twin.glb and
    an IFC into `out`, from the temperature texture baked (and calibrated) in this scene; keep: report
    keys of an earlier run that this one cannot make again (a validate run's `validation`).
    progress(done, total) after each of its stages. A folder that cannot be written is an InputError
    naming it, before anything is computed."""
    from .mesh_arrays import arrays_held

    with arrays_held():  # the target's arrays read once for the statistics, the page, the GLB and the IFC
        return _write_scene_report(scene, target, out, keep, progress)


def _write_scene_report(scene, target, out, keep, progress) -> dict:
    out = Path(out)
    outputs.check_output_folder(out)
    step = (lambda done: progress(done, 4)) if progress is not None else (lambda done: None)
    t0 = time.perf_counter()
    found, geometry, image, units = inspect_scene(scene, target)
    step(1)
    res = image.size[0]
    temp = np.full(res * res, np.nan, np.float32)
    temp[geometry.covered] = found.temperature
    temp_img = temp.reshape(res, res)
    views_img = image_values(bpy.data.images[VIEWS_IMAGE])
    vmin, vmax = outputs.display_range(temp_img)
    out.mkdir(parents=True, exist_ok=True)
    outputs.write_exr(out / "temperature.exr", temp_img)
    outputs.write_exr(out / "views.exr", views_img)
    lights = projectors(scene)
    centres = [np.array(o.matrix_world.translation) for o in lights] or [np.array(target.location) + (0, -10, 5)]
    step(2)
    outputs.write_png(out / "preview.png", preview_image(target, centres, float(vmin), float(vmax), units))
    step(3)
    settings = scene.thermal
    report = {
        "survey": bpy.path.abspath(settings.survey_path) if settings.survey_path else "",
        "name": Path(settings.survey_path).stem if settings.survey_path else bpy.path.basename(bpy.data.filepath),
        "source": f"Blender scene {scene.name!r}, image {image.name!r}",
        "resolution": res,
        "radiometry": _radiometry(settings),
        **inspection_report(found, units, scene),
        "views": {"used": [{"name": o.name} for o in lights], "rejected": []},
        "value_range_2_98": [float(vmin), float(vmax)],
        **survey_date(None),
        **(keep or {}),
    }
    geo = json.loads(settings.georeference_json) if settings.georeference_json else None
    if geo is not None:
        report["georeference"] = geo
    with georeference.placed_in_crs(scene, geo):  # GLB and IFC in the CRS, as a bake's (no-op if placed)
        report["files"] = write_deliverables(out, target, target.data.uv_layers.active.name, report, temp_img,
                                             views_img)
    report["timings"] = {"total_s": time.perf_counter() - t0}
    outputs.write_json(out / "report.json", report)
    step(4)
    return report
