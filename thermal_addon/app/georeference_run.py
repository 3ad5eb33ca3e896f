"""`thermal georeference SURVEY`: the survey's [georeference] fit and residuals, without baking."""

from __future__ import annotations

import numpy as np

from ..bake.pairing import pair_views
from ..base.errors import InputError
from ..geo.georeference import (
    ALONG_TRACK_MIN_CAMERAS,
    GeoFit,
    Similarity,
    crs_warnings,
    fit,
    fit_along_track,
    image_resolver,
    local_offset,
    locate_gcps,
    lonlat_of,
    pixel_errors,
    read_gcps,
    refine_on_pixels,
    require_determined,
    require_projected,
    resolve_crs,
)
from ..io.colmap import read_model
from ..survey.schema import load_survey
from .requests import GeoreferenceRequest


def gps_pairs(survey, model) -> tuple[list, list]:
    """(view name, thermal camera centre in the reconstruction, GPS lon/lat/height, capture time) of every view
    whose image carries a position (EXIF GPS; DJI's XMP absolute altitude preferred), and the names
    of the views whose image has none (used where present, the rest named)."""
    from ..io.pose_hints import read_pose_hints

    out, without = [], []
    for view in pair_views(survey, model)[0]:
        hints = read_pose_hints(view.image_path)
        height = hints.absolute_altitude_m if hints.absolute_altitude_m is not None else hints.gps_altitude_m
        if hints.latitude_deg is None or hints.longitude_deg is None or height is None:
            without.append(view.image_path.name)
            continue
        out.append((view.name, view.thermal_from_world.centre, (hints.longitude_deg, hints.latitude_deg, height),
                    hints.captured_at or ""))
    return out, without


def survey_fit(survey) -> tuple[GeoFit, object]:
    """The fit of the survey's [georeference] and its pyproj CRS (projected, in metres; positions
    outside its area of use are a warning that names their UTM zone)."""
    geo = survey.georeference
    if geo is None:
        raise InputError("the survey has no [georeference] section", survey.path)
    model = read_model(survey.colmap)
    gps, without = gps_pairs(survey, model) if geo["gps"] == "exif" else ([], [])
    if geo["gps"] == "exif" and len(gps) < 3:
        raise InputError(f"[georeference] gps = 'exif': only {len(gps)} images carry a GPS position", survey.path)
    warnings = [f"no GPS position in {len(without)} image(s), fitted without them: "
                + ", ".join(without[:5]) + (", ..." if len(without) > 5 else "")] if without else []
    lonlat = tuple(np.mean([g[2][:2] for g in gps], axis=0)) if gps else None
    crs = resolve_crs(geo["crs"], lonlat, survey.path)
    require_projected(crs, lonlat, survey.path)
    if gps:
        warnings += crs_warnings(crs, np.array([g[2][:2] for g in gps]), "GPS positions")
    if geo["transform"] is not None:
        try:
            transform = Similarity.from_matrix(geo["transform"])
        except InputError as exc:
            raise InputError(str(exc), survey.path) from None
        warnings += crs_warnings(crs, lonlat_of(crs, transform.translation), "the transform's origin")
        return GeoFit(transform, {}, {}, [], local_offset(transform.translation[None]), ["transform"], warnings), crs
    pairs, sources, gcps = [], [], []
    if geo["gcps"] is not None:
        gcps = read_gcps(geo["gcps"])
        locate_gcps(gcps, image_resolver(model, _views_or_none(survey, model)), geo["gcps"])
        pairs += [(g.name, g.local, g.world, g.role) for g in gcps]
        sources.append("gcps")
        warnings += crs_warnings(crs, lonlat_of(crs, np.array([g.world for g in gcps])), "ground control points")
    if gps:
        from pyproj import Transformer

        to_crs = Transformer.from_crs("EPSG:4979", crs, always_xy=True)  # WGS 84 lon, lat, ellipsoidal height
        for name, centre, (lon, lat, h), _ in gps:
            pairs.append((name, centre, np.array(to_crs.transform(lon, lat, h), np.float64), "control"))
        sources.append("gps")
    by_name = {g.name: g for g in gcps}

    def refine(transform, kept):
        # on the pixels when every kept control point was clicked in images (not mixed with GPS)
        if not all(name in by_name and by_name[name].pixels for name in kept):
            return transform
        return refine_on_pixels(transform, [by_name[name] for name in sorted(kept)])

    def pixels(transform, names):
        # the clicked GCPs' pixel errors (a name without clicks is absent: the fit then judges in metres)
        return pixel_errors(transform, [by_name[n] for n in names if n in by_name and by_name[n].pixels])

    def fit_pairs(pairs):
        return fit(pairs, sources, geo["gcps"] or survey.path, refine, pixels if gcps and not gps else None)

    if gps and geo["gps_along_track"] == "estimate" and len(gps) >= ALONG_TRACK_MIN_CAMERAS:
        order = [g[0] for g in sorted(gps, key=lambda g: (g[3], g[0]))]  # capture order (then name: DJI counts up)
        result = fit_along_track(fit_pairs, pairs, order)
    else:
        result = fit_pairs(pairs)
    require_determined(result, geo["gcps"] or survey.path)
    result.warnings = warnings + result.warnings
    return result, crs


def _views_or_none(survey, model) -> list:
    """The survey's thermal views (a GCP may be clicked in a thermal image), none when the survey's
    thermal images cannot be paired (then GCPs name COLMAP images only, and the error says so)."""
    try:
        return pair_views(survey, model)[0]
    except InputError:
        return []


def check_georeference(survey) -> tuple[list[str], list[str]]:
    """(problems, warnings) of the survey's [georeference] for `thermal check`: the whole fit, which
    reads the GCPs, finds their images and refuses a CRS a twin cannot live in."""
    if survey is None or survey.georeference is None:
        return [], []
    try:
        result, _ = survey_fit(survey)
    except InputError as exc:
        return [str(exc)], []
    return [], list(result.warnings)


def run_georeference(request: GeoreferenceRequest) -> dict:
    survey = load_survey(request.survey)
    result, crs = survey_fit(survey)
    summary = result.summary()
    summary["crs"] = crs.to_string()
    summary["crs_name"] = crs.name
    return summary
