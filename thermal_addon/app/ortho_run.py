"""`thermal ortho TWIN [--gsd G] --out ortho.tif`: the true orthophoto of a georeferenced twin.

Writes, all or nothing: ortho.tif (a Cloud-Optimised GeoTIFF through GDAL's COG driver: band 1
the temperature, float32, NaN as no-data; band 2 the views per pixel; band 3 the source of each
pixel: 0 the twin's texel, k the k-th view through the surface where the twin has no texel; the
CRS and the geotransform; overviews), ortho.png (false colour from the 2nd to the 98th
percentile of the mosaic) with its world file ortho.pgw and ortho.prj, and ortho_legend.png.
"""

from __future__ import annotations

import errno
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bake.edge_weights import SceneRays
from ..base.errors import InputError
from ..base.packages import missing_package
from ..geo.georeference import Similarity
from ..geo.ortho import (
    Ortho,
    fill_from_views,
    footprint_corners,
    grid_for,
    mesh_bounds,
    orthophoto,
    parse_bounds,
    read_uv_mesh,
    union_bounds,
    views_gsd,
    world_file,
)
from ..io.colormaps import DEFAULT, false_colour
from ..io.json_files import read_json
from ..io.outputs import (
    add_legend,
    check_file_targets,
    display_range,
    holds_output,
    read_exr,
    refuse_replacing,
    require_complete,
    staged_files,
    write_png,
)
from .console import console
from .requests import OrthoRequest

TIFF_SUFFIXES = (".tif", ".tiff")
BLOCK = 512  # COG tile size (GDAL's default)


def _read_twin(folder: Path) -> tuple:
    """report.json, the mesh's vertices, faces and UVs, temperature.exr and views.exr of a mesh twin."""
    require_complete(folder)
    report_path = folder / "report.json"
    if not report_path.is_file():
        raise InputError("no report.json here: ortho reads a folder that thermal bake wrote", folder)
    report = read_json(report_path, what="twin's report.json")
    if report.get("target") == "points":
        raise InputError("this is a point twin: an orthomosaic is made from a mesh twin (bake the survey with a "
                         "mesh, e.g. the terrain thermal init makes)", folder)
    if not report.get("georeference"):
        raise InputError("the twin is not georeferenced: add a [georeference] section to its survey (thermal "
                         "georeference checks the fit) and bake again", report_path)
    _check_georeference(report["georeference"], report_path)
    mesh_file = folder / str(report.get("mesh", "mesh.obj"))
    for f in (mesh_file, folder / "temperature.exr", folder / "views.exr"):
        if not f.is_file():
            raise InputError("a file of the twin is missing (bake into this folder again)", f)
    vertices, faces, uv = read_uv_mesh(mesh_file)
    if uv is None or not len(faces):
        raise InputError("the twin's mesh has no UV map, so its texels cannot be placed", mesh_file)
    try:
        temperature, views = read_exr(folder / "temperature.exr"), read_exr(folder / "views.exr")
    except OSError as exc:
        raise InputError(f"cannot read the twin's textures ({exc})", folder) from None
    return report, vertices, faces, uv, temperature, views


def _check_georeference(geo, report_path: Path) -> None:
    """report.json's georeference has what a mosaic needs: the CRS and the 4x4 similarity."""
    if not isinstance(geo, dict) or not isinstance(geo.get("crs"), str) or "matrix" not in geo:
        raise InputError("its georeference has no CRS or no matrix (reconstruction -> CRS): bake the twin again",
                         report_path)
    try:
        Similarity.from_matrix(geo["matrix"])
    except (InputError, ValueError, TypeError) as exc:
        raise InputError(f"its georeference matrix is not a usable 4x4 similarity ({exc}): bake the twin again",
                         report_path) from None


def _crs(spec: str, where):
    try:
        from rasterio.crs import CRS
    except ImportError:
        raise InputError(missing_package("Orthomosaics", "rasterio", "rasterio", bundled=True), where) from None
    try:
        return CRS.from_user_input(spec)
    except Exception as exc:  # rasterio's CRSError
        raise InputError(f"the twin's CRS {spec!r} is not one GDAL knows ({exc})", where) from None


def _used_views(report: dict):
    """(survey, the thermal views the twin was baked from) of report.json's survey, or (None,
    why not) when the survey cannot be read (the mosaic is then the twin alone)."""
    from ..bake.pairing import pair_views
    from ..io.colmap import read_model
    from ..survey.schema import load_survey

    try:
        survey = load_survey(report.get("survey", ""))
        views = pair_views(survey, read_model(survey.colmap))[0]
    except (InputError, OSError) as exc:
        return None, f"cannot read the survey the twin was baked from ({exc})"
    used = {v["name"] for v in report.get("views", {}).get("used", [])}
    return survey, [v for v in views if not used or v.name in used]


def _footprints(views, vertices: np.ndarray, transform: Similarity):
    """The views' ground footprints on the plane at the twin's median height (CRS)."""
    ground = float(np.median(transform.apply(vertices)[:, 2]))
    return footprint_corners([(v.camera, v.thermal_from_world) for v in views], transform, ground)


def view_reader(survey, views, report: dict, frames: bool = True):
    """read(k): view k's image as the twin's texels hold its values: decoded as the bake decoded
    it (through the frame cache), its harmonisation offset, shading and flat field (report.json's
    view records) taken off, then the radiometric line when the bake fitted or applied one."""
    from ..radiometry.harmonise import as_the_twin_holds
    from .survey_scene import view_values

    records = {r["name"]: r for r in report.get("views", {}).get("used", [])}
    line = report.get("radiometry", {})
    line = (line["slope"], line["intercept"]) if line.get("slope") is not None and line.get("intercept") is not None \
        else None

    def read(k: int) -> np.ndarray:
        view = views[k]
        record = records.get(view.name, {})
        return as_the_twin_holds(view_values(survey, view, frames), view.camera.width, view.camera.height,
                                 record.get("offset"), record.get("shading") or (), record.get("flat_field") or (),
                                 line)

    return read


def write_cog(path: Path, ortho: Ortho, crs, units: str, source_names=()):
    """The three bands into a tiled GeoTIFF in memory, then GDAL's COG driver copies it out (the
    COG driver creates by copy only): tiles, DEFLATE with the floating-point predictor, overviews."""
    import rasterio
    import rasterio.shutil
    from rasterio._err import CPLE_BaseError
    from rasterio.errors import RasterioError
    from rasterio.io import MemoryFile
    from rasterio.transform import Affine

    g = ortho.grid
    profile = {"driver": "GTiff", "width": g.width, "height": g.height, "count": 3, "dtype": "float32",
               "crs": crs, "transform": Affine.from_gdal(*g.geotransform()), "nodata": float("nan")}
    source = ortho.source if ortho.source is not None else np.where(np.isfinite(ortho.temperature), 0.0, np.nan)
    with MemoryFile() as memory:
        with memory.open(**profile) as ds:
            ds.write(ortho.temperature, 1)
            ds.write(ortho.views, 2)
            ds.write(np.asarray(source, np.float32), 3)
            for band, name in enumerate((f"temperature_{units}", "views", "source"), start=1):
                ds.set_band_description(band, name)
            ds.update_tags(1, units=units)
            ds.update_tags(3, meaning="0: the twin's texel; k >= 1: the k-th view of source_views (a JSON list), "
                                      "through the surface, where the twin has no texel")
            ds.update_tags(source="Thermal Twin true orthophoto (the texel of the highest surface per pixel, else "
                                  "the most nadir view that sees it)", source_views=json.dumps(list(source_names)))
        with memory.open() as src:
            try:
                rasterio.shutil.copy(src, str(path), driver="COG", COMPRESS="DEFLATE", PREDICTOR="3",
                                     BLOCKSIZE=str(BLOCK), OVERVIEW_RESAMPLING="AVERAGE", BIGTIFF="IF_SAFER")
            except (CPLE_BaseError, RasterioError) as exc:
                # GDAL's write errors (a full disk, a folder gone) are not OSErrors: one line naming the file
                text = str(exc)
                full = "space" in text.lower() or "write error" in text.lower()
                raise OSError(errno.ENOSPC if full else errno.EIO,
                              f"cannot write the orthomosaic ({'no space left on device? ' if full else ''}GDAL: "
                              f"{text})", str(path)) from None


@dataclass
class TwinSurface:
    """What a mosaic is made from: the twin's triangles (in the frame `transform` maps into the
    CRS), the UV of each triangle corner, and its textures (Blender row order)."""

    vertices: np.ndarray
    faces: np.ndarray
    corner_uv: np.ndarray
    temperature: np.ndarray
    views: np.ndarray
    transform: Similarity
    units: str


@dataclass
class ViewFill:
    """The views that give the pixels where the twin has no texel: each one's (camera,
    thermal_from_world) in the surface's frame, its name, and read(k), view k's image in the
    twin's units (view_reader)."""

    views: list
    names: list
    read: Callable[[int], np.ndarray]


@holds_output(lambda surface, geo, out, *_, **__: Path(out).parent)  # no bake swaps files in there meanwhile
def write_ortho(surface: TwinSurface, geo: dict, out: Path, gsd: float | None, bounds=None, footprints=None,
                started: float | None = None, fill: ViewFill | None = None) -> dict:
    """The mosaic of `surface` over bounds (default: the twin and the footprints (k, 2)) into `out`
    and the files beside it, all or nothing. geo: report.json's georeference (crs, local_offset).
    gsd None: the views' ground sampling distance (fill's views, ortho.views_gsd). fill: where
    the twin has no texel, the views through the surface (None: no-data there)."""
    started = time.perf_counter() if started is None else started
    out = Path(out)
    if out.suffix.lower() not in TIFF_SUFFIXES:
        raise InputError("the orthomosaic is a GeoTIFF: its file name must end in .tif", out)
    if out.is_dir():
        raise InputError("this is a folder: give the GeoTIFF's file name", out)
    files = ortho_files(out)
    check_file_targets(files)  # before the work, not after it
    crs = _crs(geo["crs"], out)
    rays = SceneRays(surface.vertices, surface.faces)
    if gsd is None:
        gsd = views_gsd(fill.views, rays, surface.transform.scale) if fill is not None and fill.views else None
        if gsd is None:
            raise InputError("no ground sampling distance to default to (no view of the twin to measure it from): "
                             "give --gsd", out)
    if bounds is None:
        bounds = mesh_bounds(surface.vertices, surface.transform)
        if footprints is not None and len(footprints):
            bounds = union_bounds(bounds, (*footprints.min(axis=0), *footprints.max(axis=0)))
    grid = grid_for(bounds, gsd)
    ortho = orthophoto(rays, surface.corner_uv, surface.transform, grid, surface.temperature, surface.views,
                       progress=lambda done, total: console.progress("ortho rows", done, total,
                                                                     time.perf_counter() - started))
    twin_pixels = int(np.isfinite(ortho.temperature).sum())
    if fill is not None:
        ortho = fill_from_views(ortho, rays, surface.transform, fill.views, fill.read,
                                progress=lambda done, total: console.progress(
                                    "ortho pixels from the views", done, total, time.perf_counter() - started))
    seen = np.isfinite(ortho.temperature)
    if not seen.any():
        raise InputError("no pixel of the orthomosaic has a temperature: the bounds miss the twin, or no view saw "
                         "what lies in them", out)
    # the mosaic's own 2-98 %, not the twin's range nor its extremes: one hot roof must not put a
    # whole forest into the bottom tenth of the ramp
    vmin, vmax = display_range(ortho.temperature)
    picture = false_colour(ortho.temperature, vmin, vmax, DEFAULT)
    # BGRA: no-data is transparent, so the mosaic lies over a base map in a GIS
    rgba = np.dstack([np.rint(picture[..., ::-1] * 255), np.where(seen, 255, 0)]).astype(np.uint8)
    legend = add_legend(np.ones((256, 1, 3)), vmin, vmax, surface.units, note="2-98 %")[:, 1:]
    _, png, pgw, prj, legend_png = files
    with staged_files(files) as tmp:  # one staging folder, one swap: the whole set or the previous one
        write_cog(tmp[out], ortho, crs, surface.units, fill.names if fill is not None else ())
        write_png(tmp[png], rgba)
        tmp[pgw].write_text(world_file(grid))
        tmp[prj].write_text(crs.to_wkt() + "\n")
        write_png(tmp[legend_png], legend)
    w, s, e, n = grid.bounds
    return {"out": str(out), "crs": crs.to_string(), "gsd": grid.gsd, "width": grid.width, "height": grid.height,
            "bounds": [w, s, e, n], "units": surface.units, "coverage": float(seen.mean()),
            "twin_pixels": twin_pixels, "view_pixels": int(seen.sum()) - twin_pixels,
            "surface_coverage": float(np.isfinite(ortho.surface).mean()),
            "value_range": [float(np.nanmin(ortho.temperature)), float(np.nanmax(ortho.temperature))],
            "colour_range_2_98": [vmin, vmax], "local_offset": geo.get("local_offset"),
            "files": [p.name for p in (out, png, pgw, prj, legend_png)], "seconds": time.perf_counter() - started}


def ortho_files(out: Path) -> list[Path]:
    """The set an orthomosaic writes: the GeoTIFF, its PNG with world file and projection, the legend."""
    return [out, *(out.with_suffix(s) for s in (".png", ".pgw", ".prj")), out.with_name(out.stem + "_legend.png")]


def run_ortho(request: OrthoRequest) -> dict:
    """`thermal ortho TWIN`: the mosaic of a twin folder."""
    from .twin_commands import kept_files

    started = time.perf_counter()
    folder = Path(request.twin)
    report, vertices, faces, uv, temperature, views = _read_twin(folder)
    refuse_replacing(ortho_files(Path(request.out)), request.force, kept_files(folder, report))
    geo = report["georeference"]
    transform = Similarity.from_matrix(geo["matrix"])
    surface = TwinSurface(vertices, faces, uv[faces], temperature, views, transform,
                          report.get("radiometry", {}).get("unit", "C"))
    survey, used = _used_views(report)
    warnings, footprints, fill = [], None, None
    if survey is None:
        if request.gsd is None:
            raise InputError(f"{used}: give --gsd (the default is the views' ground sampling distance)", folder)
        warnings.append(f"the mosaic is the twin alone, with no view where it has no texel and no footprint in the "
                        f"bounds: {used}")
    else:
        footprints = None if request.bounds else _footprints(used, vertices, transform)
        fill = ViewFill([(v.camera, v.thermal_from_world) for v in used], [v.name for v in used],
                        view_reader(survey, used, report, request.use_cache))
        if report.get("emissivity", {}).get("applied"):
            warnings.append("the pixels taken from the views (source band >= 1) are apparent temperatures: the "
                            "twin's emissivity correction is per component, on its texels")
    summary = write_ortho(surface, geo, Path(request.out), request.gsd,
                          parse_bounds(request.bounds) if request.bounds else None, footprints, started, fill)
    return {"twin": str(folder), **summary, "warnings": warnings}


def scene_ortho(scene, target, out: Path, gsd: float | None) -> dict:
    """Blender's Write Thermal Orthomosaic: the mosaic of the scene's baked twin (its temperature
    image on its active UV map) in the scene's georeference, as `thermal ortho` makes it of the
    baked folder: where the twin has no texel, the pixel comes from the projectors' images, each
    with the offset, shading and flat field its bake removed (kept on the projector) and the line from its
    values to the twin's (bake_result.view_line). A scene placed in its CRS is mapped from
    Blender's frame (the offset added back), else from the reconstruction frame by the fit; the
    projectors' poses are read in whichever frame the scene is (the Georeference empty's scale
    drops out of a camera's pose). gsd None: the views' own."""
    import bpy

    from ..radiometry.harmonise import as_the_twin_holds
    from ..scene import georeference as scene_geo
    from ..scene.bake_result import VIEWS_IMAGE, image_units, temperature_image, view_line
    from ..scene.mesh_arrays import triangle_uvs, world_triangles
    from ..scene.projectors import projector_values, views_from_projectors
    from ..scene.surface_sampling import image_values

    if not scene.thermal.georeference_json:
        raise InputError("the scene is not georeferenced: Place in CRS (Survey panel) from a survey with a "
                         "[georeference] section first")
    geo = json.loads(scene.thermal.georeference_json)
    image = temperature_image()
    if image is None or VIEWS_IMAGE not in bpy.data.images:
        raise InputError("no baked twin in this scene: bake it first (Bake panel)")
    vertices, faces = world_triangles(target)
    placed = scene_geo.placed(scene)
    transform = (Similarity(1.0, np.eye(3), np.asarray(geo["local_offset"], np.float64)) if placed
                 else Similarity.from_matrix(geo["matrix"]))
    surface = TwinSurface(vertices, faces, triangle_uvs(target, target.data.uv_layers.active.name),
                          image_values(image), image_values(bpy.data.images[VIEWS_IMAGE]), transform,
                          image_units(image))
    views = views_from_projectors(scene)
    warnings, fill = [], None
    line, emissivity = view_line(scene, image)
    if not views:
        warnings.append("the scene has no projectors: where the twin has no texel the mosaic has no value")
    elif line is None:
        warnings.append(f"where the twin has no texel the mosaic has no value: {emissivity}")
    else:
        def read(k: int) -> np.ndarray:
            view, proj = views[k]
            props = proj.data.thermal
            return as_the_twin_holds(projector_values(proj), view.camera.width, view.camera.height, props.offset,
                                     tuple(props.shading), tuple(props.flat_field), line)

        fill = ViewFill([(v.camera, v.thermal_from_world) for v, _ in views], [v.name for v, _ in views], read)
        if emissivity:
            warnings.append("the pixels taken from the views (source band >= 1) are apparent temperatures: the "
                            "twin's emissivity correction is per component, on its texels")
    if gsd is None and fill is None:
        raise InputError("the orthomosaic's GSD defaults to the views' own, and there is none to measure it from "
                         "here: untick GSD from the Views (Survey panel) and give the GSD")
    footprints = _footprints([v for v, _ in views], vertices, transform) if views else None
    summary = write_ortho(surface, geo, Path(out), gsd, footprints=footprints, fill=fill)
    return {**summary, "warnings": warnings}
