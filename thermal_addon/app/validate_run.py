"""`thermal validate`: the twin of every view, and how well it predicts views it was not made from.

One bake of all views (per-view cache: a rerun bakes nothing), then per held-out view a fusion
of the others' samples, rendered into the held-out view (validation.py). The folder holds the
twin of all views (the usual files), validation.json, a residual picture per held-out view and
a "Validation" section in report.html.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..bake.edge_weights import SceneRays, pixel_rays
from ..base.errors import InputError
from ..inspection.validation import (
    RESIDUAL_LIMIT_C,
    chosen_views,
    residual_file,
    residual_picture,
    residual_summary,
    texels_in_view,
)
from ..io import outputs
from ..io.colmap import read_model
from ..radiometry.flat_field import flat_image
from ..radiometry.harmonise import fit_samples, harmonisation_terms, harmonise_samples
from ..radiometry.offsets import TIMED_MODES, capture_times, kept_samples, predicted_offset, require_capture_times
from ..radiometry.shading import shading_at, shading_image
from ..survey.schema import load_survey
from .bake_run import bake_survey, georeference_section, resolved_survey, survey_cache
from .blender_file import blender_then_kernels
from .console import console
from .requests import ValidateRequest
from .run_key import input_paths
from .survey_scene import load_survey_scene, view_values
from .twin_outputs import projector_stage, write_outputs

VALIDATION_FILE = "validation.json"


def held_out_twin(samples, k: int, positions, mode: str, min_views: int, harmonise: str, seconds, bases=None,
                  everyone=None, radial=None, fit=None, texels=None):
    """The fused values of every view but k, the offset predicted for view k (0 unless the survey
    harmonises in capture time: then the others' drift at k's capture time), with
    harmonise = "shading" k's shading predicted the same way (else None), and the flat field of
    k's camera as the others estimated it (its a, b; zeros where left out). bases: every view's
    shading terms at its samples (shading.sample_bases), for "shading"; radial: every view's
    flat-field terms (flat_field.sample_radial; None: no flat field). everyone: (offsets,
    shading) of the fit of all views, where the others' shading passes start (a view less moves
    them a little). fit: harmonise.fit_samples of all views (cut once for every held-out view);
    texels: the texels whose values are wanted (the ones view k sees; NaN elsewhere), None: all."""
    others = [s for j, s in enumerate(samples) if j != k]
    t_others = np.delete(seconds, k) if harmonise in TIMED_MODES else None
    other_bases = [b for j, b in enumerate(bases) if j != k] if bases is not None else None
    start = None
    if everyone is not None and harmonise == "shading":
        start = (np.delete(np.asarray(everyone[0], np.float64), k), np.delete(np.asarray(everyone[1], np.float64), k,
                                                                              axis=0))
    other_radial = None if radial is None else radial.without(k)
    fusion, offsets, shading, flat = harmonise_samples(harmonise, others, positions, (mode,), t_others, other_bases,
                                                       start, radial=other_radial,
                                                       fit=None if fit is None else fit.without(k), texels=texels)
    value = fusion.result(mode, min_views).value
    if texels is not None:
        value, held = np.full(len(positions), np.nan, np.float32), value
        value[texels] = held
    # the drift through the filled offsets is the drift through the estimated ones: a filled view
    # sits on that piecewise-linear drift already
    predicted = predicted_offset(offsets, t_others, float(seconds[k])) if harmonise in TIMED_MODES else 0.0
    predicted_shading = shading_at(shading, t_others, float(seconds[k])) if shading is not None else None
    predicted_flat = np.zeros(2)
    if flat is not None:
        chosen = flat.cameras[int(radial.camera[k])]
        predicted_flat = np.asarray(chosen.coefficients if chosen.estimated else (0.0, 0.0), np.float64)
    return HeldOutTwin(value, predicted, predicted_shading, predicted_flat)


class HeldOutTwin(NamedTuple):
    value: np.ndarray  # the others' twin, per texel or point
    offset: float  # the offset predicted for the held-out view
    shading: np.ndarray | None  # its predicted shading (harmonise = "shading")
    flat: np.ndarray  # its camera's flat field as the others estimated it (zeros: none)


WARM_START = True  # the held-out fits start from the fit of all views (view_shading's start)


def _fit_of_all(records):
    """(offsets, shading) of the bake's fit of all views, from its view records (None without shading)."""
    if not records or not all(len(r.shading) for r in records):
        return None
    return np.array([r.offset for r in records], np.float64), np.array([r.shading for r in records], np.float64)


def _shading_of(camera, coef, flat=None):
    """A view's shading over its frame, and its flat field (0 without them)."""
    image = shading_image(coef, camera.width, camera.height) if coef is not None and len(coef) else 0.0
    if flat is not None and len(flat) and np.any(flat):
        image = image + flat_image(flat, camera.width, camera.height)
    return image


@outputs.holds_output(lambda request: request.out)
def run_validate(request: ValidateRequest) -> dict:
    survey = request.overrides.applied(load_survey(request.survey))
    out = Path(request.out)
    outputs.check_output_folder(out, input_paths(survey))
    if survey.bakes_points:
        return validate_points(request, survey, out)
    survey, texels = resolved_survey(survey)
    from ..bake.pairing import pair_views

    model_views = pair_views(survey, read_model(survey.colmap))[0]
    _check_views_left(survey, len(model_views))
    require_capture_times(model_views, survey.harmonise, survey.path, survey.capture_times)
    with blender_then_kernels():  # numba loads while the scene is read
        return _validate_mesh(request, survey, out, texels)


def _validate_mesh(request: ValidateRequest, survey, out: Path, texels) -> dict:
    """run_validate for a mesh twin: the scene and the bake of every view, each held-out view
    against the twin of the others, then the twin's outputs with validation.json beside them."""
    from ..scene.mesh_arrays import triangle_uvs, world_triangles
    from .blender_file import empty_file

    empty_file()
    t0 = time.perf_counter()
    with projector_stage(out) as images:
        scene_data = load_survey_scene(survey, progress=lambda done, total, name: console.progress(
            "projectors", done, total, time.perf_counter() - t0), frames=request.use_cache, image_folder=images)
        views = [v for v, _ in scene_data.views]
        for note in scene_data.notes:
            console.warn(note)
        held = chosen_views([v.name for v in views], request.holdout, request.views)
        # validate's own files, named once the held-out views are known: refused before the bake
        outputs.refuse_unlisted(out, files=[VALIDATION_FILE, *(residual_file(views[k].name) for k in held)])
        cache = survey_cache(survey, out) if request.use_cache else None
        samples = []
        t_bake = time.perf_counter()
        result = bake_survey(scene_data, cache=cache, modes=(survey.bake.fusion,),
                             on_view=lambda view, seen, idx, value, weight, cos: samples.append(
                                 kept_samples(idx, value, weight, cos)),
                             progress=lambda done, total, elapsed: console.progress("bake views", done, total, elapsed))
        mode, min_views, harmonise = survey.bake.fusion, survey.bake.min_views, survey.harmonise
        seconds = capture_times(views, harmonise, survey.capture_times) if harmonise in TIMED_MODES else None
        bases, radial = harmonisation_terms(harmonise, views, result.positions, samples)
        everyone = result.fusion.result(mode, min_views).value  # the twin of all views (with their offsets)
        rays = SceneRays(*world_triangles(scene_data.target))
        tri_uv = triangle_uvs(scene_data.target, scene_data.uv_name)
        fit = fit_samples(samples, result.positions, bases, radial) if harmonise != "none" else None
        held_out = HeldOut()
        start = _fit_of_all(result.views) if WARM_START else None
        for k in held:
            view = views[k]
            world_from_cam = view.thermal_from_world.inverse()
            dirs = pixel_rays(view.camera) @ world_from_cam.rotation.T
            ok = np.flatnonzero(np.all(np.isfinite(dirs), axis=1))
            ray, tri, bary = rays.first_hits(np.repeat(world_from_cam.translation[None], len(ok), 0), dirs[ok])
            # each pixel's texel: the twin of the others is fused only where the view looks
            texel = texels_in_view(result.covered, result.resolution, tri_uv, tri, bary)
            twin = held_out_twin(samples, k, result.positions, mode, min_views, harmonise, seconds, bases, start,
                                 radial, fit, np.unique(texel[texel >= 0]))
            shape = (view.camera.height, view.camera.width)

            def render(texel_values, ray=ray, texel=texel, ok=ok, shape=shape):
                image = np.full(shape[0] * shape[1], np.nan)
                image[ok[ray]] = np.where(texel >= 0, texel_values[np.maximum(texel, 0)], np.nan)
                return image.reshape(shape)

            own = view_values(survey, view, request.use_cache).astype(np.float64)
            in_bake = render(everyone) + result.views[k].offset + _shading_of(view.camera, result.views[k].shading,
                                                                              result.views[k].flat_field) - own
            held_out.add(view, k, render(twin.value) - own, in_bake, twin, len(held))
        summary = held_out.summary(survey, held_out.started - t_bake, engine=survey.bake.engine,
                                   resolution=result.resolution)
        _check_compared(survey, summary)
        write_validation = held_out.writer(summary)

        extra = {"out": str(out), "warnings": list(scene_data.notes), **georeference_section(survey)}
        if texels is not None:
            extra["texels"] = texels
        if cache is not None:
            extra["cache"] = cache.summary()
        report = write_outputs(out, scene_data, result, mode, extra=extra, started=t0, also=write_validation)
    return report


def _check_views_left(survey, n_views: int):
    """Each held-out view is predicted by the twin of the other views: [bake] min_views above their
    number leaves that twin empty, so nothing could be compared (refused before the bake)."""
    if survey.bake.min_views > n_views - 1:
        raise InputError(f"[bake] min_views = {survey.bake.min_views}, but a held-out view is predicted by the twin "
                         f"of the other {n_views - 1} views: no texel of it could be fused, no pixel compared "
                         "(lower min_views)", survey.path)


def _check_compared(survey, summary: dict):
    """A validation that compared no pixel has no figures (they would be NaN): an error, not a result."""
    if not summary["pooled"]["predicted"].get("pixels"):
        raise InputError(f"no pixel of the held-out views ({', '.join(summary['held_out'])}) was compared: the "
                         f"twin of the other views covers none of them ([bake] min_views = {survey.bake.min_views}, "
                         "the views' poses and the bake settings decide what it covers)", survey.path)


class HeldOut:
    """The held-out views' figures as they come (per view, pooled) and the files they make."""

    KEYS = ("twin", "predicted", "own_offset_removed", "in_bake")

    def __init__(self):
        self.rows, self.residuals = [], {}
        self.pooled = {key: [] for key in self.KEYS}
        self.started = time.perf_counter()

    def add(self, view, k: int, residual, in_bake, twin: HeldOutTwin, total: int):
        """residual: twin of the others minus the view; twin: held_out_twin's, with the view's
        predicted offset, shading (harmonise = "shading") and its camera's flat field."""
        predicted, predicted_shading = twin.offset, twin.shading
        both = np.isfinite(residual)
        predicted_residual = residual + predicted + _shading_of(view.camera, predicted_shading, twin.flat)
        # the view's own offset instead of the predicted one (the predicted shading kept)
        own_median = float(np.median(predicted_residual[both])) if both.any() else 0.0
        sets = dict(zip(self.KEYS, (residual, predicted_residual, predicted_residual - own_median, in_bake)))
        row = {"view": view.name, "index": k, "predicted_offset": float(predicted),
               **({"predicted_shading": [float(c) for c in predicted_shading]} if predicted_shading is not None
                  else {}),
               **({"flat_field": [float(c) for c in twin.flat]} if np.any(twin.flat) else {}),
               "covered_fraction": float(both.mean()), **{key: residual_summary(d) for key, d in sets.items()}}
        self.rows.append(row)
        for key, d in sets.items():
            self.pooled[key].append(d[np.isfinite(d)])
        self.residuals[view.name] = predicted_residual
        console.progress("held-out views", len(self.rows), total, time.perf_counter() - self.started)
        f = row["predicted"]
        if f["pixels"]:
            console.line(f"  {view.name}: {f['pixels']} px, mean |e| {f['mean_abs']:.2f}, median |e| "
                         f"{f['median_abs']:.2f}, RMSE {f['rmse']:.2f}, offset {f['offset']:+.2f}")
        else:
            console.warn(f"held-out view {view.name}: the twin covers none of its pixels")

    def summary(self, survey, bake_seconds: float, **meta) -> dict:
        return {"units": "C" if survey.values in ("celsius", "kelvin") else "raw", "fusion": survey.bake.fusion,
                "harmonise": survey.harmonise, **meta, "held_out": [r["view"] for r in self.rows],
                "pooled": {key: residual_summary(np.concatenate(parts) if parts else np.zeros(0))
                           for key, parts in self.pooled.items()},
                "per_view": self.rows, "residual_limit": RESIDUAL_LIMIT_C,
                "seconds": {"bake": bake_seconds, "validation": time.perf_counter() - self.started}}

    def writer(self, summary: dict):
        def write_validation(stage: Path) -> dict:
            for name, residual in self.residuals.items():
                outputs.write_png(stage / residual_file(name), residual_picture(residual))
            outputs.write_json(stage / VALIDATION_FILE, summary)
            return {"validation": summary}

        return write_validation


def validate_points(request: ValidateRequest, survey, out: Path) -> dict:
    """validate for a point twin: the held-out view against the points of the other views' twin
    that it sees, averaged per pixel (point_twin.points_in_view)."""
    from ..bake.pairing import pair_views
    from ..points.twin import points_in_view
    from .point_bake import bake_points, load_points, write_point_outputs

    t0 = time.perf_counter()
    cloud = load_points(survey)
    views, rejected = pair_views(survey, read_model(survey.colmap))
    held = chosen_views([v.name for v in views], request.holdout, request.views)
    _check_views_left(survey, len(views))
    require_capture_times(views, survey.harmonise, survey.path, survey.capture_times)
    samples = []
    result = bake_points(survey, cloud, views, on_view=lambda view, seen, idx, value, weight, cos: samples.append(
        kept_samples(idx, value, weight, cos)), progress=lambda d, n, e: console.progress("bake views", d, n, e))
    mode, min_views, harmonise = survey.bake.fusion, survey.bake.min_views, survey.harmonise
    seconds = capture_times(views, harmonise, survey.capture_times) if harmonise in TIMED_MODES else None
    bases, radial = harmonisation_terms(harmonise, views, result.positions, samples)
    everyone = result.fusion.result(mode, min_views).value
    fit = fit_samples(samples, result.positions, bases, radial) if harmonise != "none" else None
    held_out = HeldOut()
    for k in held:
        view = views[k]
        held_twin = held_out_twin(samples, k, result.positions, mode, min_views, harmonise, seconds, bases,
                                  radial=radial, fit=fit)
        own = view_values(survey, view, request.use_cache).astype(np.float64)
        twin, all_views = points_in_view(view.camera, view.thermal_from_world, result.positions, result.spacing,
                                         held_twin.value, everyone)
        in_bake = all_views + result.views[k].offset + _shading_of(view.camera, result.views[k].shading,
                                                                   result.views[k].flat_field) - own
        held_out.add(view, k, twin - own, in_bake, held_twin, len(held))
    summary = held_out.summary(survey, held_out.started - t0, engine="points", target="points")
    _check_compared(survey, summary)
    write_validation = held_out.writer(summary)

    return write_point_outputs(out, survey, cloud, result, views, rejected,
                               extra={"out": str(out), "warnings": [], **georeference_section(survey)},
                               started=t0, also=write_validation)
