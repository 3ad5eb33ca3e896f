"""The headless bake: survey -> scene -> projectors -> bake -> fusion -> radiometry -> outputs.

`python -m thermal_addon bake SURVEY --out DIR` and `blender -b -c thermal bake ...` run this;
the Blender operators run the same scene building (survey_scene) and bake steps.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..bake.checks import check_min_views
from ..bake.fusion import MODES
from ..bake.pairing import MISSING_THERMAL, pair_views, parse_shard
from ..base.errors import InputError
from ..io.colmap import read_model
from ..io.outputs import holds_output
from ..radiometry.harmonise import READ_TIMES
from ..radiometry.offsets import check_times_csv
from ..survey.schema import load_survey
from .blender_file import blender_then_kernels
from .console import console
from .requests import BakeRequest, FuseRequest, Overrides
from .survey_scene import SurveyScene, load_survey_scene
from .twin_outputs import projector_stage, write_outputs


def bake_steps(scene, target, views, settings, harmonise: str, seconds=READ_TIMES, cache=None, modes=MODES,
               depths=None, values_of=None, mesh_path=None, on_view=None, times_csv=None):
    """The mesh bake, composed once for both doors (`thermal bake` through bake_survey, the Bake
    panel through its modal operator): a generator that yields (views done, total, seconds) after
    each view and returns (BakeResult, warnings).

    Each view is baked (scene/bake.py), its samples kept for the survey's harmonisation (each
    view's offset, and shading, removed before the final fusion: no second bake) and the offsets
    shown on the projectors. warnings: a line per view that saw none of the mesh, naming the cause
    where it is the image (values_of(view): its values, when the door can read them); when no view
    saw any of it and the mesh faces away from every camera, an InputError naming mesh_path.
    seconds: the views' capture times for the timed modes (None: none known); by default read
    from times_csv ([thermal] capture_times) or the images' EXIF, where they have them (the
    estimates need no times: times only fill in views that share too little with the others).
    The harmonisation's own warnings (such views) come back with the others.
    modes: the fusion modes the result can give (a command that writes one passes that one: the
    median's stack is most of a bake's memory, and of its fusion time)."""
    from ..radiometry.harmonise import Harmonisation
    from ..scene.bake import iter_bake_views

    harmonisation = Harmonisation(harmonise, [v for v, _ in views], seconds, then=on_view, times_csv=times_csv)
    result = yield from iter_bake_views(scene, target, views, settings, on_view=harmonisation.keep, cache=cache,
                                        modes=modes, depths=depths)
    offsets = harmonisation.apply(result)
    # what this bake removed from each view (zero with harmonise = "none": a previous bake's must not
    # stay): shown in the Projectors panel, saved in the twin, and what the scene's orthomosaic takes
    # off a view's pixels to give them the twin's level (scene_ortho)
    for (_, proj), offset, record in zip(views, offsets, result.views):
        proj.data.thermal.offset = float(offset)
        terms = len(proj.data.thermal.shading)
        proj.data.thermal.shading = list(getattr(record, "shading", None) or ()) or [0.0] * terms
        proj.data.thermal.flat_field = list(getattr(record, "flat_field", None) or ()) or [0.0, 0.0]
    return result, harmonisation.warnings + blind_view_warnings(target, views, result.views, values_of, mesh_path)


def bake_survey(scene_data: SurveyScene, progress=None, cancelled=None, on_view=None, cache=None, modes=MODES,
                warn=None):
    """A survey's scene baked (bake_steps), blocking; each warning goes to warn(message) when given."""
    import bpy

    from ..scene.bake import run_to_end
    from .survey_scene import view_values

    survey = scene_data.survey
    steps = bake_steps(bpy.context.scene, scene_data.target, scene_data.views, survey.bake, survey.harmonise,
                       cache=cache, modes=modes, depths=(scene_data.depths_digest, scene_data.depths),
                       values_of=lambda view: view_values(survey, view), mesh_path=survey.mesh or survey.path,
                       on_view=on_view, times_csv=survey.capture_times)
    try:
        result, warnings = run_to_end(steps, progress, cancelled)
    finally:
        scene_data.depths = {}  # 1.3 MB a 640x512 view: not kept through the outputs (a later bake casts its own)
    for message in warnings:
        if warn is not None:
            warn(message)
    return result


GEOREFERENCED_FRAMES = (
    "twin.glb, inspection.ifc, points.las/.laz and thermal_twin.blend are in the CRS: the GLB and the .blend "
    "less local_offset (glTF's Y up is the height; the node extras name the CRS and offset), the IFC through "
    "its IfcMapConversion, LAS in full coordinates; mesh.*, points.ply and the textures stay in the "
    "reconstruction frame: CRS = matrix @ local")


def georeference_section(survey) -> dict:
    """report.json's "georeference" (the fit, its CRS and local offset) when the survey has one,
    and which files are in which frame."""
    if survey.georeference is None:
        return {}
    from .georeference_run import survey_fit

    result, crs = survey_fit(survey)
    return {"georeference": {**result.summary(), "crs": crs.to_string(), "crs_name": crs.name,
                             "frame": GEOREFERENCED_FRAMES}}


def resolved_survey(survey):
    """(the survey with [bake] resolution a number, report.json's "texels" or None). 'auto' is
    sized here from the views' pixel footprint on the mesh (texel_size.py); a number stays."""
    if survey.bake.resolution != "auto":
        return survey, None
    if survey.bakes_points:  # a point twin has no texture
        return survey.with_bake(resolution=2048), None
    import trimesh

    from ..bake.edge_weights import SceneRays
    from ..bake.texel_size import auto_resolution

    try:
        mesh = trimesh.load(str(survey.mesh), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds on broken files
        raise InputError(f"not a readable mesh ({type(exc).__name__}: {exc})", survey.mesh) from None
    uv = getattr(mesh.visual, "uv", None)
    uv = None if uv is None or len(uv) != len(mesh.vertices) else np.asarray(uv, np.float64)[mesh.faces]
    views, _ = pair_views(survey, read_model(survey.colmap))
    auto = auto_resolution(views, np.asarray(mesh.triangles), uv, SceneRays(mesh.vertices, mesh.faces))
    console.line(f"[bake] resolution = 'auto': {auto.resolution}^2 ({auto.note})")
    return survey.with_bake(resolution=auto.resolution), auto.summary()


def survey_cache(survey, out: Path):
    """The view cache of this survey's bake settings under out/cache."""
    from ..io.view_cache import ViewCache, bake_key, file_digest

    b = survey.bake
    settings = {name: getattr(b, name) for name in Overrides.names()}  # what a fuse of the shards re-applies
    return ViewCache(out / "cache", bake_key(survey, file_digest(survey.mesh)), survey.path, settings)


@holds_output(lambda request, *_, **__: request.out)
def run_bake(request: BakeRequest, require_cached: bool = False, extra: dict | None = None) -> dict:
    """`thermal bake` (and init --bake, fuse, a cluster's shard): the survey into request.out;
    prints progress lines with ETA.

    Views already in out/cache (a killed run, or shards gathered by `fuse`) are not baked again;
    with require_cached, a view missing from the cache is an error instead (fuse never bakes).
    Warnings (views left out or seeing nothing, damaged cache entries) go to stderr at once and
    into report.json's "warnings"."""
    from ..io.outputs import check_output_folder
    from .run_key import input_paths, run_key, up_to_date

    if request.cache_only and not request.use_cache:
        raise InputError("--cache-only bakes the views into DIR/cache, which --no-cache turns off: give one of them")
    survey = request.overrides.applied(load_survey(request.survey))
    out = Path(request.out)
    check_output_folder(out, input_paths(survey))
    if request.whole_run:
        key = (extra or {}).get("run_key") or run_key(survey, {"command": "bake", **(extra or {})}, out)
        extra = {**(extra or {}), "run_key": key}
        report = None if request.force or not request.use_cache else up_to_date(out, key)
        if report is not None:  # decided before Blender is even imported
            return {**report, "up_to_date": True}
    with blender_then_kernels():  # numba loads while the scene is read
        return _bake_into(request, survey, out, require_cached, extra)


def _bake_into(request: BakeRequest, survey, out: Path, require_cached: bool, extra: dict | None) -> dict:
    """run_bake once it is known that the survey is baked: the views paired, baked (or taken from
    the cache) and the twin written."""
    survey, texels = resolved_survey(survey)
    if texels is not None:
        extra = {**(extra or {}), "texels": texels}
    from .blender_file import empty_file

    empty_file()
    t0 = time.perf_counter()
    model_views, rejected = pair_views(survey, read_model(survey.colmap))
    shard = parse_shard(request.views, len(model_views))
    check_min_views(survey.bake.min_views, len(model_views), path=survey.path)
    check_times_csv(model_views, survey.harmonise, survey.capture_times)  # before any view is baked
    warnings = []
    georeference = georeference_section(survey)

    def warn(message):
        warnings.append(message)
        console.warn(message)

    if survey.bakes_points:
        from .point_bake import run_point_bake

        for r in rejected:
            if r["kind"] == MISSING_THERMAL:
                warn(f"{r['image']}: {r['reason']} (left out)")
        return run_point_bake(survey, out, model_views, shard, rejected, warnings, warn,
                              not request.use_cache, {**(extra or {}), **georeference},
                              require_cached=require_cached, cache_only=request.cache_only)
    cache = survey_cache(survey, out) if request.use_cache else None
    if cache is not None:
        cache.warn = warn
    if require_cached:
        missing = [v.name for v in model_views[shard] if not cache.path(v).is_file()]
        if missing:
            raise InputError(f"{len(missing)} views are in none of the shards ({', '.join(missing[:5])}"
                             f"{', ...' if len(missing) > 5 else ''}); bake them with --views first")
    with projector_stage(out) as images:  # the projectors' images are files: memory flat in the views
        started = time.perf_counter()
        scene_data = load_survey_scene(survey, shard, progress=lambda done, total, name: console.progress(
            "projectors", done, total, time.perf_counter() - started), cache=cache,
            frames=request.use_cache, image_folder=images)
        for r in scene_data.rejected:
            if r["kind"] == MISSING_THERMAL:
                warn(f"{r['image']}: {r['reason']} (left out)")
        for note in scene_data.notes:
            warn(note)

        result = bake_survey(scene_data, cache=cache, modes=(survey.bake.fusion,), warn=warn,
                             progress=lambda done, total, elapsed: console.progress("bake views", done, total, elapsed))
        extra = {**(extra or {}), "out": str(out), "warnings": warnings, **georeference}
        if cache is not None:
            extra["cache"] = cache.summary()
        if request.cache_only:  # a cluster shard: the fuse writes the outputs
            return extra
        return write_outputs(out, scene_data, result, survey.bake.fusion, extra=extra, started=t0)


def blind_view_warnings(target, views, records, values_of=None, mesh_path=None) -> list[str]:
    """A warning per view that gave no sample, naming the cause where it is the image (no finite
    value); when no view gave one and the mesh faces away from every camera, an error saying so."""
    from ..bake.blind_views import blank_image_warning, check_mesh_faces_cameras, image_is_blank

    by_name = {view.name: view for view, _ in views}
    blind = [r for r in records if r.used_texels == 0]
    if blind and len(blind) == len(records):
        from ..scene.mesh_arrays import world_triangles

        vertices, faces = world_triangles(target)
        check_mesh_faces_cameras(vertices, faces, [(v.camera, v.thermal_from_world) for v in by_name.values()],
                                 mesh_path)
    warnings = []
    for record in blind:
        view = by_name.get(record.name)
        if view is not None and values_of is not None and image_is_blank(values_of(view)):
            warnings.append(blank_image_warning(record.name, view.image_path.name))
        else:
            warnings.append(f"view {record.name} sees none of the mesh ({record.seen_texels} texels reached, "
                            f"{record.rejected}): check its pose, camera and the bake settings")
    return warnings


@holds_output(lambda request, extra=None: request.out)
def run_fuse(request: FuseRequest, extra: dict | None = None) -> dict:
    """Gather the view caches of shard folders into request.out and fuse them as one run would
    (extra: more report keys, the cluster's for bake --cluster, and its run_key: the twin keyed as
    the local bake it equals).

    The shards' bake settings are taken from their cache manifests (the same cache keys, the same
    samples). The fusion mode is request.fusion when given; else the shards' mode when they agree;
    else the survey's [bake] fusion, and the report says which and why."""
    import json

    from ..io.outputs import check_output_folder
    from ..io.view_cache import MANIFEST, gather
    from .run_key import input_paths

    out = Path(request.out)
    named = request.survey
    if not named:  # the survey the first shard names, when it can be read (gather names a damaged one)
        try:
            named = json.loads((Path(request.shards[0]) / "cache" / MANIFEST).read_text()).get("survey")
        except (OSError, ValueError, AttributeError):
            named = None
    if named:  # before the shards' views are gathered into out/cache
        check_output_folder(out, input_paths(load_survey(named)))
    manifests = gather([str(s) for s in request.shards], out / "cache", one_survey=not request.survey)
    survey = request.survey or manifests[0].get("survey")
    if not survey:
        raise InputError("the shards do not name their survey: pass --survey")
    settings = manifests[0].get("settings", {})  # the shards' own: the same cache key, the same result
    modes = sorted({m.get("settings", {}).get("fusion") for m in manifests} - {None})
    if request.fusion:
        fusion, source = request.fusion, "--fusion"
    elif len(modes) > 1:
        fusion = None  # the survey's [bake] fusion
        source = f"the survey's [bake] fusion (the shards were baked with {', '.join(modes)})"
        console.line(f"note: the shards were baked with fusion {', '.join(modes)}; fusing with the survey's [bake] "
                     "fusion (--fusion chooses)")
    else:
        fusion, source = settings.get("fusion"), "the shards"
    overrides = Overrides(**{**{k: settings.get(k) for k in Overrides.names()}, "fusion": fusion})
    return run_bake(BakeRequest(Path(survey), out, overrides, force=request.force), require_cached=True,
                    extra={"fusion_from": source, **(extra or {})})
