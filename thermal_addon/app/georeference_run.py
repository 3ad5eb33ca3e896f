"""`thermal georeference SURVEY`: the survey's [georeference] fit and residuals, without baking."""

from __future__ import annotations

import numpy as np

from ..colmap_io import read_model
from ..errors import InputError
from ..georeference import GeoFit, Similarity, fit, local_offset, locate_gcps, read_gcps, refine_on_pixels, resolve_crs
from ..survey import load_survey


def gps_pairs(survey, model) -> list:
    """(image name, camera centre in the reconstruction, GPS in lon/lat/height) of every image
    whose metadata has a position (EXIF GPS, DJI XMP absolute altitude preferred)."""
    from ..pose_hints import read_pose_hints

    out = []
    for image in model.images.values():
        path = survey.thermal_images / image.name
        if not path.is_file():
            continue
        hints = read_pose_hints(path)
        height = hints.absolute_altitude_m if hints.absolute_altitude_m is not None else hints.gps_altitude_m
        if hints.latitude_deg is None or hints.longitude_deg is None or height is None:
            continue
        out.append((image.name, image.cam_from_world.centre, (hints.longitude_deg, hints.latitude_deg, height)))
    return out


def survey_fit(survey) -> tuple[GeoFit, object]:
    """The fit of the survey's [georeference] and its pyproj CRS."""
    geo = survey.georeference
    if geo is None:
        raise InputError("the survey has no [georeference] section", survey.path)
    model = read_model(survey.colmap)
    gps = gps_pairs(survey, model) if geo["gps"] == "exif" else []
    if geo["gps"] == "exif" and len(gps) < 3:
        raise InputError(f"[georeference] gps = 'exif': only {len(gps)} images carry a GPS position", survey.path)
    lonlat = tuple(np.mean([g[2][:2] for g in gps], axis=0)) if gps else None
    crs = resolve_crs(geo["crs"], lonlat, survey.path)
    if geo["transform"] is not None:
        transform = Similarity.from_matrix(geo["transform"])
        return GeoFit(transform, {}, {}, [], local_offset(transform.translation[None]), ["transform"]), crs
    pairs, sources, gcps = [], [], []
    if geo["gcps"] is not None:
        gcps = read_gcps(geo["gcps"])
        locate_gcps(gcps, model, geo["gcps"])
        pairs += [(g.name, g.local, g.world, g.role) for g in gcps]
        sources.append("gcps")
    if gps:
        from pyproj import Transformer

        to_crs = Transformer.from_crs("EPSG:4979", crs, always_xy=True)  # WGS 84 lon, lat, ellipsoidal height
        for name, centre, (lon, lat, h) in gps:
            pairs.append((name, centre, np.array(to_crs.transform(lon, lat, h), np.float64), "control"))
        sources.append("gps")
    by_name = {g.name: g for g in gcps}

    def refine(transform, kept):
        # on the pixels when every kept control point was clicked in images (not mixed with GPS)
        if not all(name in by_name and by_name[name].pixels for name in kept):
            return transform
        return refine_on_pixels(transform, [by_name[name] for name in sorted(kept)], model)

    return fit(pairs, sources, survey.path, refine), crs


def run_georeference(args) -> dict:
    survey = load_survey(args.survey)
    result, crs = survey_fit(survey)
    summary = result.summary()
    summary["crs"] = crs.to_string()
    summary["crs_name"] = crs.name
    return summary
