"""The point twin: a survey's views baked onto every point of a cloud (point_twin.py), fused,
calibrated and written as the cloud with its thermal scalar fields. No Blender scene is made:
everything a point twin needs is computed from the files.

`thermal bake` comes here when [bake] target = "points" (or "auto" with points and no mesh).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..bake.blind_views import blank_image_warning, check_cloud_near_cameras, image_is_blank
from ..bake.fusion import MODES, Fusion
from ..bake.projection import decode_samples
from ..bake.view_stream import stream_views
from ..base.errors import InputError
from ..geo.georeference import Similarity, add_crs_coordinates, resolve_crs, scale_of
from ..inspection.summary import inspect_samples
from ..io import outputs
from ..io.colmap import read_model
from ..io.colormaps import false_colour_bytes
from ..io.point_clouds import (
    APPARENT_FIELD,
    COMPONENT_FIELD,
    RAW_FIELD,
    STD_FIELD,
    TEMPERATURE_FIELD,
    VIEWS_FIELD,
    PointCloud,
    read_cloud,
    write_las,
    write_ply,
)
from ..io.pose_hints import views_metadata
from ..points.components import point_components
from ..points.twin import (
    NEIGHBOURS,
    local_spacing,
    neighbours,
    occluders,
    orient_normals,
    plane_normals,
    point_picture,
    project_points,
    splat_spacing,
    view_votes,
)
from ..radiometry.harmonise import Harmonisation
from ..radiometry.probe_fit import calibrate_fused
from ..report.html import write_components_csv, write_html
from .console import console
from .survey_scene import view_values

# every file a point bake can write (a run into a folder holding one that no run of ours wrote is refused)
POINT_FILES = ("points.ply", "points.las", "points.laz", "preview.png", "report.json", "components.csv", "report.html",
               "thermal_twin.blend")


@dataclass
class PointResult:
    fusion: Fusion
    views: list  # ViewRecord per view
    positions: np.ndarray
    normals: np.ndarray
    spacing: np.ndarray
    normals_from: str  # "file" or "estimated"
    timings: dict
    harmonisation: dict = field(default_factory=dict)  # report.json's "harmonisation" (Harmonisation.apply)


def load_points(survey) -> PointCloud:
    """[reconstruction] points, or the COLMAP model's sparse points when the survey gives none."""
    if survey.points is not None:
        return read_cloud(survey.points)
    model = read_model(survey.colmap)
    if not len(model.points.xyz):
        raise InputError("[bake] target = 'points' with no [reconstruction] points, and the COLMAP model has no "
                         "3D points either", survey.colmap)
    return PointCloud(survey.colmap, np.asarray(model.points.xyz, np.float64), None,
                      {"colmap_point_id": np.asarray(model.points.ids, np.int32),
                       "red": model.points.rgb[:, 0], "green": model.points.rgb[:, 1], "blue": model.points.rgb[:, 2],
                       "reprojection_error_px": np.asarray(model.points.error, np.float32),
                       "track_length": np.asarray(model.points.track_lengths, np.int32)})


def bake_points(survey, cloud: PointCloud, views, cache=None, on_view=None, progress=None,
                modes=MODES, orient_views=None) -> PointResult:
    """Every view's samples at every point, streamed into the fusion (the per-view cache as a mesh
    bake's). Normals: the file's, else estimated and oriented by the views that see each point
    (orient_views, default views; made only when a view is not in the cache)."""
    t0 = time.perf_counter()
    positions = cloud.xyz
    dist, idx = neighbours(positions, NEIGHBOURS)
    spacing = local_spacing(dist)
    discs = splat_spacing(dist)  # the splats' discs: no holes between points sampled at random
    del dist
    timings = {"neighbours_s": time.perf_counter() - t0, "bake_s": 0.0, "fusion_s": 0.0}
    state = {"normals": cloud.normals, "from": "file" if cloud.normals is not None else "estimated"}

    def normals():
        if state["normals"] is None:  # the first view not in the cache needs them
            t = time.perf_counter()
            estimate, state["noise"], state["surfels"] = occluders(positions, idx, plane_normals(positions, idx), discs)
            votes = np.zeros(len(positions), np.int32)
            for view in orient_views or views:
                votes += view_votes(view.camera, view.thermal_from_world, positions, estimate, discs,
                                    state["noise"], state["surfels"])
            state["normals"] = orient_normals(estimate, votes)
            timings["orientation_s"] = time.perf_counter() - t
        elif "noise" not in state:  # the file's normals: the noise about their planes, and the discs
            _, state["noise"], state["surfels"] = occluders(positions, idx, state["normals"], discs)
        return state["normals"]

    if cache is not None:
        cache.prepare(np.arange(len(positions)))
    fusion = Fusion(len(positions), modes)
    cos_min = math.cos(math.radians(survey.bake.max_incidence_deg))
    def sample(view):
        tv = time.perf_counter()
        oriented = timings.get("orientation_s", 0.0)
        nrm = normals()
        tv += timings.get("orientation_s", 0.0) - oriented  # the normals' one-off orientation: not this view's
        px, _ = project_points(view.camera, view.thermal_from_world, positions, nrm, discs,
                               view_values(survey, view), survey.bake.edge_margin_px, survey.bake.lookup,
                               state["noise"], state["surfels"])
        record, *samples = decode_samples(view, px, positions, nrm, cos_min)
        record.engine = "points"
        return record, samples, {"bake_s": time.perf_counter() - tv}

    records = []
    for k, record in stream_views(views, len(positions), fusion, sample, cache=cache, on_view=on_view,
                                  timings=timings):
        records.append(record)
        if progress is not None:
            progress(k + 1, len(views), time.perf_counter() - t0)
    timings["total_s"] = time.perf_counter() - t0
    return PointResult(fusion, records, positions, state["normals"], spacing, state["from"], timings)


def bake_point_survey(survey, cloud, views, cache=None, progress=None, orient_views=None, warn=None) -> PointResult:
    """bake_points with the survey's harmonisation (offsets estimated from the kept samples)."""
    harmonisation = Harmonisation(survey.harmonise, views, times_csv=survey.capture_times)
    result = bake_points(survey, cloud, views, cache=cache, on_view=harmonisation.keep, progress=progress,
                         orient_views=orient_views)
    harmonisation.apply(result)
    for message in harmonisation.warnings:
        (warn or console.warn)(message)
    return result


def write_point_outputs(out: Path, survey, cloud: PointCloud, result: PointResult, views, rejected, extra=None,
                        started=None, also=None, write_blend: bool = True) -> dict:
    """points.ply (and points.las/.laz for a LAS/LAZ input), preview.png and report.json, all of one run."""
    mode = survey.bake.fusion
    fused = result.fusion.result(mode, survey.bake.min_views)
    seen = np.isfinite(fused.value)
    if not seen.any():
        from .twin_outputs import EmptyTwin

        raise EmptyTwin(f"no point was seen by at least {survey.bake.min_views} view(s) ([bake] min_views)",
                        survey.path)
    values, radiometry = calibrate_fused(survey, result.positions, fused.value.astype(np.float64))
    scale = abs(radiometry.get("slope", 1.0)) if survey.values == "raw" and radiometry["unit"] == "C" else 1.0
    ids, components = point_components(cloud, survey)
    # each point stands for the patch of surface its spacing spans (a texel's area, on a mesh)
    geo = (extra or {}).get("georeference")
    found = inspect_samples(result.positions, ids, values, result.spacing ** 2, fused.count, components,
                            survey.boundary_margin_m, survey.min_anomaly_area_m2, radiometry["unit"],
                            extremes_min_views=survey.extremes_min_views,
                            length_scale=scale_of(geo))
    fields = {}
    if radiometry["unit"] == "C":
        if found.emissivity["applied"]:
            fields[APPARENT_FIELD] = values.astype(np.float32)
            values = found.temperature
        fields[TEMPERATURE_FIELD] = values.astype(np.float32)
        if survey.values == "raw":
            fields[RAW_FIELD] = fused.value.astype(np.float32)
    else:
        fields[RAW_FIELD] = fused.value.astype(np.float32)
    fields[VIEWS_FIELD] = fused.count.astype(np.int32)
    fields[STD_FIELD] = (fused.std * scale).astype(np.float32)
    if components:
        fields[COMPONENT_FIELD] = ids.astype(np.int32)
    shown = values[seen]
    vmin, vmax = (float(v) for v in np.percentile(shown, [2, 98]))
    best = int(np.argmax([r.used_texels for r in result.views]))
    colours = false_colour_bytes(values, vmin, vmax, bgr=True)
    picture = point_picture(views[best].camera, views[best].thermal_from_world, result.positions, colours)
    with outputs.staged_outputs(out, replaces=POINT_FILES) as stage:
        files = {"points.ply": "the cloud with " + ", ".join(fields) + " per point"}
        write_ply(stage / "points.ply", cloud, fields)
        if geo is not None:  # the GIS copy, in the CRS (points.ply stays in the reconstruction frame)
            name = "points" + (cloud.path.suffix.lower() if cloud.path.suffix.lower() in (".las", ".laz") else ".laz")
            write_las(stage / name, cloud, fields, (Similarity.from_matrix(geo["matrix"]), resolve_crs(geo["crs"])))
            files[name] = f"the cloud in {geo['crs']} with the same fields as extra bytes"
        elif cloud.path.suffix.lower() in (".las", ".laz"):
            name = "points" + cloud.path.suffix.lower()
            write_las(stage / name, cloud, fields)
            files[name] = "the input LAS with the same fields as extra bytes"
        outputs.write_png(stage / "preview.png", picture)
        files["preview.png"] = f"the point twin from {views[best].name}"
        report = {
            "survey": str(survey.path), "name": survey.name, "target": "points", "engine": "points",
            "fusion": mode, "radiometry": radiometry, "units": radiometry["unit"],
            "points": {"file": str(cloud.path), "count": len(cloud), "crs": cloud.crs,
                       "normals": result.normals_from,
                       "median_spacing": float(np.median(result.spacing))},
            "coverage": {"points": len(cloud), "points_seen": int(seen.sum()), "fraction_seen": float(seen.mean()),
                         "mean_views": float(fused.count[seen].mean())},
            "views": {"used": [asdict(r) for r in result.views], "rejected": rejected,
                      "metadata": views_metadata(views)},
            "timings": result.timings, "value_range_2_98": [vmin, vmax], "files": files,
            **({"harmonisation": result.harmonisation} if result.harmonisation else {}),
            "components": found.statistics, "component_table": [c.to_dict() for c in components],
            "anomalies": [a.to_dict() for a in found.anomalies], "emissivity": found.emissivity,
            "boundary_margin_m": found.boundary_margin_m, "extremes_min_views": found.extremes_min_views,
            "versions": _versions(), **(extra or {}),
        }
        add_crs_coordinates(report)
        write_components_csv(stage / "components.csv", report)
        files["components.csv"] = "per-component statistics (area from the points' spacing)"
        write_html(stage / "report.html", report, stage / "preview.png", None,
                   point_twin_3d(result.positions, values, ids, components, report))
        files["report.html"] = "self-contained report, the twin in 3D as points"
        if also is not None:  # a command's own files beside the twin's (validate), and its report keys
            report.update(also(stage))
        if started is not None:
            report["timings"]["wall_s"] = time.perf_counter() - started
        files["thermal_twin.blend"] = ("the point twin as points in false colour (Blender)" if write_blend else
                                       "skipped: baked in Blender, the point twin was added to the open scene")
        outputs.write_json(stage / "report.json", report)
        if write_blend:
            _save_blend(stage, report, views)
    return report


def point_twin_3d(xyz, values, ids, components, report: dict) -> dict:
    """The report's 3D view of a point twin (report_viewer.point_payload)."""
    from ..io.colormaps import DEFAULT, table
    from ..report.svg_charts import component_styles
    from ..report.viewer import point_payload

    vmin, vmax = report["value_range_2_98"]
    names = {c.id: c.name for c in components}
    ids = np.zeros(len(xyz), np.int64) if ids is None else ids
    untagged = {0: "untagged" if "untagged" in report["components"] else "points"}
    return point_payload(xyz, values, ids, names or untagged, component_styles(report["components"]),
                         report.get("anomalies", []), report.get("units", "C"), vmin, vmax, table(DEFAULT))


def _versions() -> dict:
    import platform
    import sys

    import bpy

    from .. import __version__

    return {"thermal_twin": __version__, "blender": bpy.app.version_string, "python": sys.version.split()[0],
            "numpy": np.__version__, "platform": platform.platform()}


def _save_blend(folder: Path, report: dict, views):
    """thermal_twin.blend: what Add Point Twin makes of this folder, framed by the review camera
    with the legend in its view (as a mesh twin's), in a file of its own."""
    import bpy

    from ..scene.georeference import placed_in_crs
    from ..scene.point_twin import import_point_twin
    from ..scene.twin_view import review_ready
    from .blender_file import empty_file
    from .twin_outputs import pack_and_save

    empty_file()
    obj = import_point_twin(folder)
    vmin, vmax = report["value_range_2_98"]
    centres = [v.thermal_from_world.centre for v in views]
    with review_ready(bpy.context.scene, obj, centres, float(vmin), float(vmax), report["units"]):
        with placed_in_crs(bpy.context.scene, report.get("georeference")):
            pack_and_save(folder / "thermal_twin.blend")


def run_point_bake(survey, out: Path, model_views, shard, rejected, warnings: list, warn, no_cache: bool,
                   extra: dict | None = None, require_cached: bool = False, cache_only: bool = False,
                   write_blend: bool = True, progress=None) -> dict:
    """The CLI's point bake (bake_run.run_bake hands over here): views `shard` of the survey's
    views; with cache_only, into DIR/cache only (a shard); with require_cached (fuse), every view
    from the cache. Normals are oriented by all the survey's views, so shards sample as one run."""
    from ..io.view_cache import ViewCache, bake_key, file_digest

    t0 = time.perf_counter()
    cloud = load_points(survey)
    check_cloud_near_cameras(cloud.xyz, np.array([v.thermal_from_world.centre for v in model_views]), cloud.path)
    for note in cloud.notes:
        warn(note)
    views = model_views[shard]
    source = cloud.path.name if survey.points is not None else "the COLMAP model's sparse points"
    console.line(f"point twin: {len(cloud)} points from {source}, {len(views)} views")
    cache = None
    if not no_cache:
        source = cloud.path if cloud.path.is_file() else cloud.path / "points3D.bin"
        digest = file_digest(source) if source.is_file() else "colmap-" + str(len(cloud))
        settings = {"fusion": survey.bake.fusion, "max_incidence_deg": survey.bake.max_incidence_deg}
        cache = ViewCache(out / "cache", bake_key(survey, "points-" + digest), survey.path, settings)
        cache.warn = warn
    if require_cached:
        missing = [v.name for v in views if cache is None or not cache.path(v).is_file()]
        if missing:
            raise InputError(f"{len(missing)} views are in none of the shards ({', '.join(missing[:5])}"
                             f"{', ...' if len(missing) > 5 else ''}); bake them with --views first")
    result = bake_point_survey(survey, cloud, views, cache=cache, orient_views=model_views, warn=warn,
                               progress=progress or (lambda done, total, elapsed: console.progress(
                                   "bake views", done, total, elapsed)))
    by_name = {view.name: view for view in views}
    for record in result.views:
        if record.used_texels == 0:
            view = by_name.get(record.name)
            if view is not None and image_is_blank(view_values(survey, view)):
                warn(blank_image_warning(record.name, view.image_path.name))
            else:
                warn(f"view {record.name} sees none of the points ({record.seen_texels} reached, {record.rejected})")
    extra = {**(extra or {}), "out": str(out), "warnings": warnings}
    if cache is not None:
        extra["cache"] = cache.summary()
    if cache_only:
        return extra
    return write_point_outputs(out, survey, cloud, result, views, rejected, extra=extra, started=t0,
                               write_blend=write_blend)


@outputs.holds_output(lambda survey_path, out, *_, **__: out)
def bake_point_twin_here(survey_path, out, progress=None):
    """Blender's Bake Point Twin: the command line's point bake into `out` (its cache, its files but
    the .blend), then the point twin added to the open scene (nothing else in it changes)."""
    from ..bake.pairing import MISSING_THERMAL, pair_views
    from ..io.outputs import check_output_folder
    from ..scene.point_twin import import_point_twin
    from ..survey.schema import load_survey
    from .run_key import input_paths

    survey = load_survey(survey_path)
    if not survey.bakes_points:
        raise InputError("this survey bakes a mesh (Bake Thermal Texture); a point twin needs [reconstruction] "
                         "points or [bake] target = 'points'", survey.path)
    out = Path(out)
    check_output_folder(out, input_paths(survey))
    model_views, rejected = pair_views(survey, read_model(survey.colmap))
    warnings = [f"{r['image']}: {r['reason']} (left out)" for r in rejected if r["kind"] == MISSING_THERMAL]
    report = run_point_bake(survey, out, model_views, slice(None), rejected, warnings, warnings.append, False,
                            write_blend=False, progress=progress)
    return report, import_point_twin(out)
