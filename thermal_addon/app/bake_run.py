"""The headless bake: survey -> scene -> projectors -> bake -> fusion -> radiometry -> outputs.

`python -m thermal_addon bake SURVEY --out DIR` and `blender -b -c thermal bake ...` run this;
the Blender operators run the same scene building (survey_scene) and bake steps.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..bake_checks import check_min_views
from ..colmap_io import read_model
from ..errors import InputError
from ..fusion import MODES
from ..harmonise import check_times_csv
from ..outputs import holds_output
from ..survey import load_survey
from ..views import MISSING_THERMAL, pair_views, parse_shard
from .console import console
from .survey_scene import SurveyScene, load_survey_scene
from .twin_outputs import write_outputs


def bake_survey(scene_data: SurveyScene, progress=None, cancelled=None, on_view=None, cache=None, modes=MODES):
    """The bake; with [thermal] harmonise = "offset", each view's offset against the consensus is
    estimated from the kept samples and removed before the final fusion (no second bake).
    modes: the fusion modes the result can give (a command that writes one passes that one: the
    median's stack is most of a bake's memory, and of its fusion time)."""
    import bpy

    from ..harmonise import kept_samples
    from ..scene.bake import bake_views
    from .harmonised import harmonised, record_harmonisation

    harmonise = scene_data.survey.harmonise != "none"
    views = [v for v, _ in scene_data.views]
    samples = []

    def keep(view, seen, idx, value, weight, cos):
        if harmonise:
            samples.append(kept_samples(idx, value, weight, cos))
        if on_view is not None:
            on_view(view, seen, idx, value, weight, cos)

    result = bake_views(bpy.context.scene, scene_data.target, scene_data.views, scene_data.survey.bake,
                        progress=progress, cancelled=cancelled, on_view=keep, cache=cache, modes=modes,
                        depths=(scene_data.depths_digest, scene_data.depths))
    scene_data.depths = {}  # 1.3 MB a 640x512 view: not kept through the outputs (a later bake casts its own)
    if harmonise:
        result.fusion, offsets, shading = harmonised(scene_data.survey.harmonise, views, samples, result.positions,
                                                     result.fusion.modes, scene_data.survey.capture_times)
        record_harmonisation(result.views, offsets, shading)
        for (_, proj), offset in zip(scene_data.views, offsets):
            proj.data.thermal.offset = float(offset)  # shown in the Projectors panel, saved in the twin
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

    from ..edge_weights import SceneRays
    from ..texel_size import auto_resolution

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
    from ..view_cache import ViewCache, bake_key, file_digest

    b = survey.bake
    settings = {"resolution": b.resolution, "fusion": b.fusion, "max_incidence_deg": b.max_incidence_deg,
                "device": b.device, "engine": b.engine}
    return ViewCache(out / "cache", bake_key(survey, file_digest(survey.mesh)), survey.path, settings)


@holds_output(lambda args, *_, **__: args.out)
def run_bake(args, require_cached: bool = False, extra: dict | None = None) -> dict:
    """CLI entry: bake the survey into args.out; prints progress lines with ETA.

    Views already in out/cache (a killed run, or shards gathered by `fuse`) are not baked again;
    with require_cached, a view missing from the cache is an error instead (fuse never bakes).
    Warnings (views left out or seeing nothing, damaged cache entries) go to stderr at once and
    into report.json's "warnings"."""
    from ..outputs import check_output_folder
    from .run_key import input_paths, run_key, up_to_date

    survey = load_survey(args.survey).with_bake(resolution=args.resolution, fusion=args.fusion,
                                                 max_incidence_deg=args.max_incidence_deg, device=args.device,
                                                 engine=getattr(args, "engine", None))
    out = Path(args.out)
    check_output_folder(out, input_paths(survey))
    if getattr(args, "views", None) is None and not getattr(args, "cache_only", False):  # a whole run
        key = run_key(survey, {"command": "bake", **(extra or {})}, out)
        extra = {**(extra or {}), "run_key": key}
        report = None if getattr(args, "force", False) or getattr(args, "no_cache", False) else up_to_date(out, key)
        if report is not None:  # decided before Blender is even imported
            return {**report, "up_to_date": True}
    survey, texels = resolved_survey(survey)
    if texels is not None:
        extra = {**(extra or {}), "texels": texels}
    from .blender_file import empty_file

    empty_file()
    t0 = time.perf_counter()
    model_views, rejected = pair_views(survey, read_model(survey.colmap))
    shard = parse_shard(getattr(args, "views", None), len(model_views))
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
                              getattr(args, "no_cache", False), {**(extra or {}), **georeference},
                              require_cached=require_cached, cache_only=getattr(args, "cache_only", False))
    cache = None if getattr(args, "no_cache", False) else survey_cache(survey, out)
    if cache is not None:
        cache.warn = warn
    if require_cached:
        missing = [v.name for v in model_views[shard] if not cache.path(v).is_file()]
        if missing:
            raise InputError(f"{len(missing)} views are in none of the shards ({', '.join(missing[:5])}"
                             f"{', ...' if len(missing) > 5 else ''}); bake them with --views first")
    started = time.perf_counter()
    scene_data = load_survey_scene(survey, shard, progress=lambda done, total, name: console.progress(
        "projectors", done, total, time.perf_counter() - started), cache=cache,
        frames=not getattr(args, "no_cache", False))
    for r in scene_data.rejected:
        if r["kind"] == MISSING_THERMAL:
            warn(f"{r['image']}: {r['reason']} (left out)")
    for note in scene_data.notes:
        warn(note)

    result = bake_survey(scene_data, cache=cache, modes=(survey.bake.fusion,),
                         progress=lambda done, total, elapsed: console.progress("bake views", done, total, elapsed))
    _say_why_views_are_blind(scene_data, result.views, warn)
    extra = {**(extra or {}), "out": str(out), "warnings": warnings, **georeference}
    if cache is not None:
        extra["cache"] = cache.summary()
    if getattr(args, "cache_only", False):  # a cluster shard: the fuse writes the outputs
        return extra
    return write_outputs(out, scene_data, result, survey.bake.fusion, extra=extra, started=t0)


def _say_why_views_are_blind(scene_data: SurveyScene, records, warn) -> None:
    """A warning per view that gave no sample, naming the cause where it is the image (no finite
    value); when no view gave one and the mesh faces away from every camera, an error saying so."""
    from ..blind_views import blank_image_warning, check_mesh_faces_cameras, image_is_blank
    from .survey_scene import view_values

    views = {view.name: view for view, _ in scene_data.views}
    blind = [r for r in records if r.used_texels == 0]
    if blind and len(blind) == len(records):
        from ..scene.mesh_arrays import world_triangles

        vertices, faces = world_triangles(scene_data.target)
        check_mesh_faces_cameras(vertices, faces, [(v.camera, v.thermal_from_world) for v in views.values()],
                                 scene_data.survey.mesh or scene_data.survey.path)
    for record in blind:
        view = views.get(record.name)
        if view is not None and image_is_blank(view_values(scene_data.survey, view)):
            warn(blank_image_warning(record.name, view.image_path.name))
        else:
            warn(f"view {record.name} sees none of the mesh ({record.seen_texels} texels reached, "
                 f"{record.rejected}): check its pose, camera and the bake settings")


@holds_output(lambda args: args.out)
def run_fuse(args) -> dict:
    """Gather the view caches of shard folders into args.out and fuse them as one run would.

    The shards' bake flags are repeated (the same cache keys, the same samples). The fusion mode
    is args.fusion when given; else the shards' mode when they agree; else the survey's [bake]
    fusion, and the report says which and why."""
    import json

    from ..outputs import check_output_folder
    from ..view_cache import MANIFEST, gather
    from .run_key import input_paths

    out = Path(args.out)
    named = args.survey
    if not named:  # the survey the first shard names, when it can be read (gather names a damaged one)
        try:
            named = json.loads((Path(args.shards[0]) / "cache" / MANIFEST).read_text()).get("survey")
        except (OSError, ValueError, AttributeError):
            named = None
    if named:  # before the shards' views are gathered into out/cache
        check_output_folder(out, input_paths(load_survey(named)))
    manifests = gather(args.shards, out / "cache")
    survey = args.survey or manifests[0].get("survey")
    if not survey:
        raise InputError("the shards do not name their survey: pass --survey")
    args.survey = survey
    wanted = getattr(args, "fusion", None)
    for name, value in manifests[0].get("settings", {}).items():
        setattr(args, name, value)  # the shards' flags: the same cache key, the same result
    modes = sorted({m.get("settings", {}).get("fusion") for m in manifests} - {None})
    if wanted:
        args.fusion, source = wanted, "--fusion"
    elif len(modes) > 1:
        args.fusion = None  # the survey's [bake] fusion
        source = f"the survey's [bake] fusion (the shards were baked with {', '.join(modes)})"
        console.line(f"note: the shards were baked with fusion {', '.join(modes)}; fusing with the survey's [bake] "
                     "fusion (--fusion chooses)")
    else:
        source = "the shards"
    return run_bake(args, require_cached=True, extra={"fusion_from": source})
