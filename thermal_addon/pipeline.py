"""The headless bake: survey -> scene -> projectors -> bake -> fusion -> radiometry -> outputs.

`python -m thermal_addon bake SURVEY --out DIR` and `blender -b -c thermal bake ...` run this;
the Blender operator runs the same `build_scene` and `bake_survey` steps.
"""

from __future__ import annotations

import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .colmap_io import read_model
from .errors import InputError
from .outputs import display_range
from .survey import Survey, load_survey
from .thermal_images import read_thermal
from .views import pair_views


@dataclass
class SurveyScene:
    survey: Survey
    target: object  # the bpy mesh object baked
    views: list  # [(ThermalView, projector object)]
    rejected: list
    uv_name: str
    mesh_had_uv: bool


def parse_shard(spec: str | None, n: int) -> slice:
    if not spec:
        return slice(0, n)
    try:
        a, b = spec.split(":")
        start, stop = int(a or 0), int(b or n)
    except ValueError:
        raise InputError(f"--views takes A:B (a range of view indices), got {spec!r}") from None
    if not 0 <= start < stop:
        raise InputError(f"--views {spec}: need 0 <= A < B")
    return slice(start, min(stop, n))


def build_scene(survey: Survey, shard: slice | None = None, progress=print, parents=None,
                keep=None) -> SurveyScene:
    """Mesh, projectors (with edge-aware weights) in the current Blender file; all or nothing.

    parents maps COLMAP image names to camera objects: each projector is parented to the RGB
    camera of its view, so moving that camera moves its projector (and the rig stays fixed).
    """
    import bpy

    from .edge_weights import SceneRays, weight_image
    from .scene import projectors as proj
    from .scene.bake import ensure_uv
    from .scene.collections import kind_collection
    from .scene.component_sources import tag_after_join, tag_before_join
    from .scene.mesh_arrays import triangle_components, world_triangles
    from .scene.mesh_import import import_mesh
    from .scene.registration import ensure_registered
    from .scene.transaction import atomic

    ensure_registered()
    if survey.mesh is None:
        raise InputError("[reconstruction] mesh is required for a texture bake", survey.path)
    model = read_model(survey.colmap)
    views, rejected = pair_views(survey, model)
    views = views[shard] if shard is not None else views
    if keep is not None:  # e.g. leave-one-out: every view but one
        views = [v for v in views if keep(v)]
    meshes = import_mesh(survey.mesh, split=survey.component_source == "objects")
    rows_before = len(bpy.context.scene.thermal.components)
    try:
        tag_before_join(bpy.context.scene, survey, meshes)
        target = _single_target(bpy, meshes)
        meshes = [target]
        tag_after_join(bpy.context.scene, survey, target)
        had_uv = bool(target.data.uv_layers)
        uv_name = ensure_uv(target)
        rays = SceneRays(*world_triangles(target), labels=triangle_components(target))
        with atomic() as txn:
            coll = kind_collection("Projectors", txn)
            made = []
            for k, view in enumerate(views):
                values = read_thermal(view.image_path, survey.format, survey.nodata, kelvin=survey.values == "kelvin",
                                      rjpeg_celsius=survey.values == "celsius")
                if values.shape != (view.camera.height, view.camera.width):
                    raise InputError(f"image is {values.shape[1]}x{values.shape[0]}, the thermal camera "
                                     f"{view.camera.width}x{view.camera.height}", view.image_path)
                depth, labels = rays.depth_and_labels(view.camera, view.thermal_from_world)
                weights = weight_image(depth, survey.bake.edge_margin_px, labels, survey.bake.component_edge_px)
                image = proj.thermal_image(f"Thermal {view.name}", values, weights, txn)
                parent = (parents or {}).get(view.colmap_image)
                obj = proj.create_projector(f"Projector {view.name}", view, image, coll, txn,
                                            lookup=survey.bake.lookup, parent=parent)
                made.append((view, obj))
                if progress:
                    progress(f"projector {k + 1}/{len(views)}: {view.name}")
    except BaseException:
        for obj in meshes:
            data = obj.data
            bpy.data.objects.remove(obj)
            bpy.data.meshes.remove(data)
        rows = bpy.context.scene.thermal.components
        while len(rows) > rows_before:
            rows.remove(len(rows) - 1)
        raise
    return SurveyScene(survey, target, made, rejected, uv_name, had_uv)


def load_survey_scene(survey: Survey, progress=None) -> SurveyScene:
    """What "Load Survey" does in Blender: COLMAP cameras and points, the mesh, the projectors."""
    from .scene.colmap_import import import_colmap

    imported = import_colmap(survey.colmap, survey.rgb_images)
    parents = {o.data.thermal.image_name: o for o in imported.cameras}
    try:
        return build_scene(survey, progress=progress, parents=parents)
    except BaseException:

        from .scene.transaction import _remove

        for obj in imported.cameras + ([imported.points] if imported.points else []):
            data = obj.data
            _remove(obj)
            _remove(data)
        raise


def views_from_projectors(scene) -> list:
    """(ThermalView, projector) for every projector in the scene, posed where it is now (live edits count)."""
    from .conventions import cam_from_world_of_blender
    from .scene.projectors import projectors
    from .views import ThermalView

    out = []
    for obj in projectors(scene):
        props = obj.data.thermal
        camera = props.camera.to_camera()
        pose = cam_from_world_of_blender(np.array(obj.matrix_world))
        view = ThermalView(int(obj.get("thermal_view", len(out))), obj.name, Path(props.camera.image_name), camera,
                           pose, props.camera.image_name, -1)
        out.append((view, obj))
    return out


def _single_target(bpy, meshes):
    from .scene.selection import select_only

    if len(meshes) == 1:
        return meshes[0]
    select_only(meshes)
    bpy.ops.object.join()
    return bpy.context.view_layer.objects.active


def bake_survey(scene_data: SurveyScene, progress=None, cancelled=None, on_view=None, cache=None):
    """The bake; with [thermal] harmonise = "offset", each view's offset against the consensus is
    estimated from the kept samples and removed before the final fusion (no second bake)."""
    import bpy

    from .harmonise import fuse, smooth_offsets, view_offsets
    from .scene.bake import BakeSettings, bake_views

    s = scene_data.survey.bake
    settings = BakeSettings(resolution=s.resolution, max_incidence_deg=s.max_incidence_deg, min_views=s.min_views,
                            device=s.device, chunks=s.chunks)
    harmonise = scene_data.survey.harmonise in ("offset", "smooth")
    seconds = capture_times(scene_data) if scene_data.survey.harmonise == "smooth" else None
    samples = []

    def keep(view, seen, idx, value, weight):
        if harmonise:
            samples.append((idx.astype(np.int32), value.astype(np.float32), weight.astype(np.float32)))
        if on_view is not None:
            on_view(view, seen, idx, value, weight)

    result = bake_views(bpy.context.scene, scene_data.target, scene_data.views, settings, progress=progress,
                        cancelled=cancelled, on_view=keep, cache=cache)
    if harmonise:
        offsets = view_offsets(samples, len(result.covered))
        if seconds is not None:
            offsets = smooth_offsets(offsets, seconds)
        result.fusion = fuse(samples, offsets, len(result.covered), result.fusion.modes)
        for record, (_, proj), offset in zip(result.views, scene_data.views, offsets):
            record.offset = float(offset)
            proj.data.thermal.offset = float(offset)  # shown in the Projectors panel, saved in the twin
    return result


def capture_times(scene_data: SurveyScene) -> np.ndarray:
    """Seconds since the first view, from each thermal image's EXIF capture time."""
    from .harmonise import capture_seconds
    from .pose_hints import read_pose_hints

    stamps = []
    for view, _ in scene_data.views:
        if view.image_path.suffix.lower() not in (".jpg", ".jpeg"):
            raise InputError("[thermal] harmonise = 'smooth' needs capture times, and this image has no EXIF",
                             view.image_path)
        stamp = read_pose_hints(view.image_path).captured_at
        if not stamp:
            raise InputError("[thermal] harmonise = 'smooth' needs capture times: no DateTimeOriginal here",
                             view.image_path)
        stamps.append(stamp)
    return capture_seconds(stamps)


def calibrate(survey: Survey, result, raw_fused: np.ndarray):
    """Degrees C per covered texel and the radiometry section of the report."""
    from .radiometry import fit_line, read_probes, sample_at_probes

    if survey.values in ("celsius", "kelvin"):
        return raw_fused, {"source": "values are degrees C", "unit": "C"}
    if survey.slope is not None:
        fit = {"source": "known line", "slope": survey.slope, "intercept": survey.intercept, "unit": "C"}
        return survey.slope * raw_fused + survey.intercept, fit
    if survey.probes is not None:
        probes = sample_at_probes(read_probes(survey.probes), result.positions, raw_fused)
        line = fit_line([p.raw for p in probes], [p.temperature_c for p in probes])
        fit = {"source": "probes", "unit": "C", **line.to_dict(),
               "probe_readings": [{"xyz": p.xyz, "temperature_c": p.temperature_c, "raw": p.raw, "texels": p.texels}
                                  for p in probes]}
        return line.apply(raw_fused), fit
    return raw_fused, {"source": "none: raw values, no calibration", "unit": "raw"}


def write_outputs(out: Path, scene_data: SurveyScene, result, mode: str, extra=None, started=None):
    """temperature.exr (+ raw.exr), views.exr, std.exr, mesh, report.json, preview.png, thermal_twin.blend.

    extra: more report keys; started: perf_counter() at the start of the run (for timings.wall_s)."""
    import bpy

    from . import outputs
    from .scene.deliverables import inspection_report, survey_date, write_deliverables
    from .scene.review import preview_image

    survey = scene_data.survey
    fused = result.fusion.result(mode, survey.bake.min_views)
    temperature, radiometry = calibrate(survey, result, fused.value.astype(np.float64))
    temperature = temperature.astype(np.float32)
    std = fused.std * (abs(survey.slope) if survey.slope is not None and survey.values == "raw" else 1.0)
    if radiometry.get("source") == "probes":
        std = fused.std * abs(radiometry["slope"])
    out.mkdir(parents=True, exist_ok=True)
    found = inspect_result(scene_data, result, temperature, fused.count, radiometry["unit"])
    if found.emissivity["applied"]:  # keep what the camera saw beside the object temperature
        outputs.write_exr(out / "apparent.exr", result.texture(temperature))
        temperature = found.temperature.astype(np.float32)
    temp_img = result.texture(temperature)
    outputs.write_exr(out / "temperature.exr", temp_img)
    if survey.values == "raw" and radiometry["unit"] == "C":
        outputs.write_exr(out / "raw.exr", result.texture(fused.value))
    views_img = result.texture(fused.count.astype(np.float32), fill=0.0)
    outputs.write_exr(out / "views.exr", views_img)
    outputs.write_exr(out / "std.exr", result.texture(std))
    mesh_file = _write_mesh(out, scene_data)
    vmin, vmax = show_result(scene_data.target, result, temp_img, fused.count, scene_data.uv_name)
    bpy.data.images["Thermal Temperature"]["thermal_units"] = radiometry["unit"]
    preview = preview_image(scene_data.target, [v.thermal_from_world.centre for v, _ in scene_data.views],
                            float(vmin), float(vmax), radiometry["unit"])
    outputs.write_png(out / "preview.png", preview)
    report = {
        "survey": str(survey.path),
        "name": survey.name,
        "fusion": mode,
        "resolution": result.resolution,
        "radiometry": radiometry,
        **inspection_report(found, radiometry["unit"], bpy.context.scene),
        "views": {"used": [vars(r) for r in result.views], "rejected": scene_data.rejected,
                  "metadata": view_metadata(scene_data.views)},
        "timings": result.timings,
        "mesh": mesh_file,
        "value_range_2_98": [float(vmin), float(vmax)],
        **survey_date(survey.date),
    }
    report["files"] = write_deliverables(out, scene_data.target, scene_data.uv_name, report, temp_img, views_img)
    report.update(extra or {})
    if started is not None:
        report["timings"]["wall_s"] = time.perf_counter() - started
    outputs.write_json(out / "report.json", report)
    _pack_and_save(out / "thermal_twin.blend")
    return report


def view_metadata(views) -> dict:
    """Capture time, GPS and gimbal angles of every JPEG thermal view (what its EXIF/XMP says)."""
    from .pose_hints import read_pose_hints

    out = {}
    for view, _ in views:
        if view.image_path.suffix.lower() in (".jpg", ".jpeg"):
            try:
                out[view.name] = read_pose_hints(view.image_path).to_dict()
            except InputError as exc:
                out[view.name] = {"error": str(exc)}
    return out


def inspect_result(scene_data: SurveyScene, result, apparent, counts, units):
    """Emissivity, statistics and anomalies of a bake; anomalies also go to the scene (list, markers)."""
    import bpy

    from .scene.inspect_scene import inspect_texels

    return inspect_texels(bpy.context.scene, scene_data.target, result.resolution, result.covered, result.positions,
                          result.component, apparent, counts, units)


def show_result(target, result, value_texture, counts, uv_name):
    """Result images in Blender and the false-colour review on the target; returns the range."""
    from .scene import review

    vmin, vmax = display_range(value_texture)
    image = review.float_image("Thermal Temperature", value_texture)
    views = review.float_image("Thermal Views", result.texture(counts.astype(np.float32), fill=0.0))
    image.use_fake_user = views.use_fake_user = True  # results: kept in the .blend even when nothing shows them
    review.show_review(target, image, vmin, vmax, uv_name)
    return vmin, vmax


def apply_result(scene, target, result, mode: str, min_views: int = 1) -> str:
    """The operator's ending: fused values as images and the review material; a one-line summary."""
    fused = result.fusion.result(mode, min_views)
    texture = result.texture(fused.value)
    uv_name = target.data.uv_layers.active.name
    vmin, vmax = show_result(target, result, texture, fused.count, uv_name)
    settings = scene.thermal
    settings.display_min, settings.display_max = vmin, vmax
    seen = float(np.isfinite(fused.value).mean()) if len(fused.value) else 0.0
    return (f"Baked {len(result.views)} views ({mode}) into Thermal Temperature: {seen:.0%} of texels seen, "
            f"{result.timings['total_s']:.1f} s")


def _write_mesh(out: Path, scene_data: SurveyScene) -> str:
    import bpy

    src = scene_data.survey.mesh
    if scene_data.mesh_had_uv:
        dst = out / ("mesh" + src.suffix.lower())
        shutil.copyfile(src, dst)
        mtl = src.with_suffix(".mtl")
        if src.suffix.lower() == ".obj" and mtl.is_file():
            shutil.copyfile(mtl, out / mtl.name)
        return dst.name
    from .scene.selection import select_only

    dst = out / "mesh.obj"
    select_only([scene_data.target])
    bpy.ops.wm.obj_export(filepath=str(dst), export_selected_objects=True, export_uv=True, export_materials=False,
                          forward_axis="Y", up_axis="Z", apply_modifiers=False)
    return dst.name


def _pack_and_save(path: Path):
    import bpy

    from .outputs import atomic_path

    for image in bpy.data.images:
        if image.source == "GENERATED" and image.is_float and not image.packed_file:
            image.pack()
    with atomic_path(path) as tmp:
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=True)


def survey_cache(survey, out: Path):
    """The view cache of this survey's bake settings under out/cache."""
    from .view_cache import ViewCache, bake_key, file_digest

    b = survey.bake
    settings = {"resolution": b.resolution, "fusion": b.fusion, "max_incidence_deg": b.max_incidence_deg,
                "device": b.device}
    return ViewCache(out / "cache", bake_key(survey, file_digest(survey.mesh)), survey.path, settings)


def run_bake(args, require_cached: bool = False) -> dict:
    """CLI entry: bake the survey into args.out; prints progress lines with ETA.

    Views already in out/cache (a killed run, or shards gathered by `fuse`) are not baked again;
    with require_cached, a view missing from the cache is an error instead (fuse never bakes)."""
    import bpy

    survey = load_survey(args.survey).with_bake(resolution=args.resolution, fusion=args.fusion,
                                                 max_incidence_deg=args.max_incidence_deg, device=args.device)
    out = Path(args.out)
    bpy.ops.wm.read_homefile(use_empty=True)
    t0 = time.perf_counter()
    model_views = pair_views(survey, read_model(survey.colmap))[0]
    shard = parse_shard(getattr(args, "views", None), len(model_views))
    cache = None if getattr(args, "no_cache", False) else survey_cache(survey, out)
    if require_cached:
        missing = [v.name for v in model_views[shard] if not cache.path(v).is_file()]
        if missing:
            raise InputError(f"{len(missing)} views are in none of the shards ({', '.join(missing[:5])}"
                             f"{', ...' if len(missing) > 5 else ''}); bake them with --views first")
    scene_data = build_scene(survey, shard, progress=lambda m: print(m, file=sys.stderr, flush=True))

    def progress(done, total, elapsed):
        eta = elapsed / done * (total - done)
        print(f"bake: view {done}/{total}, {elapsed:.1f} s elapsed, ETA {eta:.1f} s", file=sys.stderr, flush=True)

    result = bake_survey(scene_data, progress=progress, cache=cache)
    extra = {"out": str(out)} if cache is None else {"out": str(out), "cache": cache.summary()}
    if getattr(args, "cache_only", False):  # a cluster shard: the fuse writes the outputs
        return extra
    return write_outputs(out, scene_data, result, survey.bake.fusion, extra=extra, started=t0)


def run_fuse(args) -> dict:
    """Gather the view caches of shard folders into args.out and fuse them as one run would."""
    from .view_cache import gather

    out = Path(args.out)
    manifest = gather(args.shards, out / "cache")
    survey = args.survey or manifest.get("survey")
    if not survey:
        raise InputError("the shards do not name their survey: pass --survey")
    args.survey = survey
    for name, value in manifest.get("settings", {}).items():
        setattr(args, name, value)  # the shards' flags: the same cache key, the same result
    return run_bake(args, require_cached=True)
