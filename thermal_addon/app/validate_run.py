"""`thermal validate`: the twin of every view, and how well it predicts views it was not made from.

One bake of all views (per-view cache: a rerun bakes nothing), then per held-out view a fusion
of the others' samples, rendered into the held-out view (validation.py). The folder holds the
twin of all views (the usual files), validation.json, a residual picture per held-out view and
a "Validation" section in report.html.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import outputs
from ..edge_weights import SceneRays, pixel_rays
from ..harmonise import capture_times, fuse, kept_samples, predicted_offset, smooth_offsets, view_offsets
from ..survey import load_survey
from ..validation import RESIDUAL_LIMIT_C, chosen_views, residual_file, residual_picture, residual_summary, twin_in_view
from .bake_run import bake_survey, survey_cache
from .console import console
from .survey_scene import load_survey_scene, view_values
from .twin_outputs import write_outputs

VALIDATION_FILE = "validation.json"


def held_out_twin(samples, k: int, n_texels: int, mode: str, min_views: int, harmonise: str, seconds):
    """The fused values of every view but k, and the offset predicted for view k (0 unless the
    survey harmonises in capture time: then the drift fitted to the others, evaluated at k's time)."""
    others = [s for j, s in enumerate(samples) if j != k]
    offsets = np.zeros(len(others))
    predicted = 0.0
    if harmonise in ("offset", "smooth"):
        offsets = view_offsets(others, n_texels)
        if harmonise == "smooth":
            t_others = np.delete(seconds, k)
            predicted = predicted_offset(offsets, t_others, float(seconds[k]))
            offsets = smooth_offsets(offsets, t_others)
    value = fuse(others, offsets, n_texels, (mode,)).result(mode, min_views).value
    return value, predicted


def run_validate(args) -> dict:
    import bpy

    from ..scene.mesh_arrays import triangle_uvs, world_triangles

    survey = load_survey(args.survey).with_bake(resolution=args.resolution, fusion=args.fusion,
                                                 engine=getattr(args, "engine", None), device=args.device)
    out = Path(args.out)
    outputs.check_output_folder(out)
    bpy.ops.wm.read_homefile(use_empty=True)
    t0 = time.perf_counter()
    scene_data = load_survey_scene(survey, progress=lambda done, total, name: console.progress(
        "projectors", done, total, time.perf_counter() - t0))
    views = [v for v, _ in scene_data.views]
    held = chosen_views([v.name for v in views], args.holdout, args.views)
    cache = None if args.no_cache else survey_cache(survey, out)
    samples = []
    t_bake = time.perf_counter()
    result = bake_survey(scene_data, cache=cache,
                         on_view=lambda view, seen, idx, value, weight, cos: samples.append(
                             kept_samples(idx, value, weight, cos)),
                         progress=lambda done, total, elapsed: console.progress("bake views", done, total, elapsed))
    mode, min_views, harmonise = survey.bake.fusion, survey.bake.min_views, survey.harmonise
    seconds = capture_times(views) if harmonise == "smooth" else None
    n = len(result.covered)
    everyone = result.fusion.result(mode, min_views).value  # the twin of all views (with their offsets)
    rays = SceneRays(*world_triangles(scene_data.target))
    tri_uv = triangle_uvs(scene_data.target, scene_data.uv_name)
    rows, residuals, pooled = [], {}, {"twin": [], "predicted": [], "own_offset_removed": [], "in_bake": []}
    t_val = time.perf_counter()
    for done, k in enumerate(held):
        view = views[k]
        value, predicted = held_out_twin(samples, k, n, mode, min_views, harmonise, seconds)
        world_from_cam = view.thermal_from_world.inverse()
        dirs = pixel_rays(view.camera) @ world_from_cam.rotation.T
        ok = np.flatnonzero(np.all(np.isfinite(dirs), axis=1))
        ray, tri, bary = rays.first_hits(np.repeat(world_from_cam.translation[None], len(ok), 0), dirs[ok])
        shape = (view.camera.height, view.camera.width)

        def render(texel_values, ray=ray, tri=tri, bary=bary, ok=ok, shape=shape):
            flat = np.full(shape[0] * shape[1], np.nan)
            flat[ok] = twin_in_view(result.texture(texel_values), tri_uv, ray, tri, bary, len(ok))
            return flat.reshape(shape)

        own = view_values(survey, view).astype(np.float64)
        residual = render(value) - own
        in_bake = render(everyone) + result.views[k].offset - own
        both = np.isfinite(residual)
        own_median = float(np.median(residual[both])) if both.any() else 0.0
        figures = {"twin": residual_summary(residual), "predicted": residual_summary(residual + predicted),
                   "own_offset_removed": residual_summary(residual - own_median), "in_bake": residual_summary(in_bake)}
        for key, d in (("twin", residual), ("predicted", residual + predicted),
                       ("own_offset_removed", residual - own_median), ("in_bake", in_bake)):
            pooled[key].append(d[np.isfinite(d)])
        rows.append({"view": view.name, "index": k, "predicted_offset": float(predicted),
                     "covered_fraction": float(both.mean()), **figures})
        residuals[view.name] = residual + predicted
        console.progress("held-out views", done + 1, len(held), time.perf_counter() - t_val)
        f = figures["predicted"]
        if f["pixels"]:
            console.line(f"  {view.name}: {f['pixels']} px, mean |e| {f['mean_abs']:.2f}, median |e| "
                         f"{f['median_abs']:.2f}, RMSE {f['rmse']:.2f}, offset {f['offset']:+.2f}")
        else:
            console.warn(f"held-out view {view.name}: the twin covers none of its pixels")
    units = "C" if survey.values in ("celsius", "kelvin") else "raw"
    summary = {"units": units, "fusion": mode, "harmonise": harmonise, "engine": survey.bake.engine,
               "resolution": result.resolution, "held_out": [r["view"] for r in rows],
               "pooled": {key: residual_summary(np.concatenate(parts) if parts else np.zeros(0))
                          for key, parts in pooled.items()},
               "per_view": rows, "residual_limit": RESIDUAL_LIMIT_C,
               "seconds": {"bake": t_val - t_bake, "validation": time.perf_counter() - t_val}}

    def write_validation(stage: Path) -> dict:
        for name, residual in residuals.items():
            outputs.write_png(stage / residual_file(name), residual_picture(residual))
        outputs.write_json(stage / VALIDATION_FILE, summary)
        return {"validation": summary}

    extra = {"out": str(out), "warnings": []}
    if cache is not None:
        extra["cache"] = cache.summary()
    report = write_outputs(out, scene_data, result, mode, extra=extra, started=t0, also=write_validation)
    return report
