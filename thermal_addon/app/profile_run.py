"""`thermal profile TWIN --at x,y,z [--radius R]`: every view's reading at a 3D point of a baked twin
(mesh or points), with the reason for each view left out: the Point Profile of Blender, headless.

The point is the surface point nearest to x,y,z: on the twin's mesh (closest point on its
triangles), or the nearest point of a point twin. Each view is tested as the bake tests it
(profile.point_profile); occlusion is a ray against the mesh, or for a cloud, any other point
within half its spacing of the segment from the camera to the point.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..bake.edge_weights import SceneRays, weight_image
from ..bake.pairing import pair_views
from ..base.errors import InputError
from ..geo.georeference import Similarity
from ..inspection.profile import point_profile
from ..io.colmap import read_model
from ..io.json_files import read_json
from ..io.outputs import require_complete
from ..io.point_clouds import TEMPERATURE_FIELD, read_cloud
from ..points.twin import NEIGHBOURS, fill_holes, plane_normals, splat_depth
from ..survey.schema import load_survey
from .requests import ProfileRequest
from .survey_scene import view_values

SELF_M = 1e-6  # a hit this close before the point (reconstruction units, relative) is the point itself
FAR = 10.0  # --at may lie this many times the model's bounding-box diagonal away from the box, no farther


def parse_point(text: str) -> np.ndarray:
    try:
        xyz = np.array([float(v) for v in text.split(",")], np.float64)
    except ValueError:
        xyz = np.zeros(0)
    if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
        raise InputError(f"--at takes x,y,z (three numbers in the twin's frame), got {text!r}")
    return xyz


def lengths(d: np.ndarray) -> np.ndarray:
    """Euclidean lengths of the rows of d without overflow (hypot scales; a squared sum of 1e160s is inf)."""
    d = np.atleast_2d(d)
    return np.hypot(np.hypot(d[:, 0], d[:, 1]), d[:, 2])


def check_near(at: np.ndarray, xyz: np.ndarray, what: str):
    """--at within FAR bounding-box diagonals of the model: farther, the nearest surface point is an
    arbitrary one of the model's side, not a point the user meant."""
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    diagonal = float(lengths(hi - lo)[0])
    away = float(lengths(at - np.clip(at, lo, hi))[0])
    if away > FAR * max(diagonal, 1e-9):
        raise InputError(f"--at {', '.join(f'{c:g}' for c in at)} lies {away:.4g} from the {what} (its bounding box "
                         f"spans {diagonal:.4g}, and --at may be at most {FAR:g} times that away): give a point on or "
                         "near the twin, in its frame (the reconstruction's)")


def closest_on_triangles(vertices: np.ndarray, faces: np.ndarray, p: np.ndarray):
    """(closest point, its triangle) over all triangles, vectorised (Ericson's region tests): one
    query, so no spatial index is worth building."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp, cp = p - b, p - c
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v, w = vb * denom, vc * denom
        out = a + ab * v[:, None] + ac * w[:, None]  # inside the face
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    regions = [
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[:, None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[:, None]),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + (c - b) * t_bc[:, None]),
    ]
    for mask, point in reversed(regions):  # the first region that applies wins, as in the scalar test
        out = np.where(mask[:, None], point, out)
    k = int(np.nanargmin(lengths(out - p)))
    return out[k], k


def _mesh_twin(folder: Path, report: dict):
    import trimesh

    mesh_file = folder / str(report.get("mesh", "mesh.obj"))
    if not mesh_file.is_file():
        raise InputError("the twin's mesh file is missing (bake into this folder again)", mesh_file)
    mesh = trimesh.load(str(mesh_file), force="mesh", process=False)
    rays = SceneRays(np.asarray(mesh.vertices), np.asarray(mesh.faces))

    def locate(at):
        check_near(at, np.asarray(mesh.vertices, np.float64), "twin's mesh")
        point, tri = closest_on_triangles(np.asarray(mesh.vertices), np.asarray(mesh.faces), at)
        return point, mesh.face_normals[tri], {}

    def occluded(centre, point):
        d = point - centre
        dist = float(np.linalg.norm(d))
        hit = rays.first_hit_distance(centre[None], (d / dist)[None])[0]
        return hit < dist * (1 - 1e-4) - SELF_M

    def depth(view):
        return rays.depth_map(view.camera, view.thermal_from_world)

    return locate, occluded, depth


def _point_twin(folder: Path, report: dict, radius: float | None):
    cloud = read_cloud(folder / "points.ply")
    spacing = float(report.get("points", {}).get("median_spacing", 0.0)) or 0.01
    xyz = cloud.xyz
    fused = cloud.attributes.get(TEMPERATURE_FIELD, cloud.attributes.get("raw"))
    located = {}

    def locate(at):
        check_near(at, xyz, "twin's points")
        d = lengths(xyz - at)
        k = int(np.argmin(d))
        hood = np.argsort(d)[:NEIGHBOURS + 1]
        normal = cloud.normals[k] if cloud.normals is not None else plane_normals(xyz, hood[None, 1:], rows=[k])[0]
        around = {}
        if radius is not None and fused is not None:
            inside = d <= radius
            values = np.asarray(fused, np.float64)[inside]
            values = values[np.isfinite(values)]
            around = {"radius": radius, "points": int(inside.sum()), "fused_points": int(values.size)}
            if values.size:
                around.update(mean=float(values.mean()), min=float(values.min()), max=float(values.max()))
        located["normal"] = normal / max(np.linalg.norm(normal), 1e-12)
        return xyz[k], normal, around

    def occluded(centre, point):
        seg = point - centre
        length = float(np.linalg.norm(seg))
        u = seg / length
        rel = xyz - centre
        along = rel @ u
        # not the point's own surface: seen at incidence theta, its neighbours within `spacing` of
        # the segment reach spacing / cos(theta) along it
        cos = max(abs(float(u @ located["normal"])), 0.1)
        between = (along > 0) & (along < length - spacing * (2 + 1 / cos))
        off = np.linalg.norm(rel[between] - along[between, None] * u, axis=1)
        return bool(np.any(off < 0.5 * spacing))  # each point stands for a disc of half its spacing

    def depth(view):
        buffer = splat_depth(view.camera, view.thermal_from_world, xyz, np.full(len(xyz), spacing))[0]
        return fill_holes(buffer)

    return locate, occluded, depth


def run_profile(request: ProfileRequest) -> dict:
    folder = Path(request.twin)
    require_complete(folder)
    report_path = folder / "report.json"
    if not report_path.is_file():
        raise InputError("no report.json here: profile reads a folder that thermal bake wrote", folder)
    report = read_json(report_path, what="twin's report.json")
    survey = load_survey(request.survey or report.get("survey", ""))
    at = parse_point(request.at)
    geo = report.get("georeference") or {}
    to_crs = Similarity.from_matrix(geo["matrix"]) if geo.get("matrix") else None
    if request.crs:
        if to_crs is None:
            raise InputError("--crs: the twin is not georeferenced (its survey has no [georeference])", report_path)
        at = (at[None] - to_crs.translation) @ to_crs.rotation / to_crs.scale  # the inverse similarity
        at = at[0]
    if request.radius is not None and not request.radius > 0:
        raise InputError(f"--radius must be a positive distance, got {request.radius}")
    views = pair_views(survey, read_model(survey.colmap))[0]
    points = report.get("target") == "points"
    locate, occluded, depth = (_point_twin(folder, report, request.radius) if points
                               else _mesh_twin(folder, report))
    point, normal, around = locate(at)
    # the normal's side: the one most views are on (a cloud's estimated normals have no sign)
    sides = [np.sign((v.thermal_from_world.centre - point) @ normal) for v in views]
    if sum(sides) < 0:
        normal = -normal

    def images(view):
        values = view_values(survey, view).astype(np.float64)
        weights = weight_image(depth(view), survey.bake.edge_margin_px).astype(np.float64)
        valid = np.isfinite(values)
        return np.where(weights > 0, values, np.nan), weights, valid

    entries = point_profile(point, normal, views, images, occluded, survey.bake.max_incidence_deg)
    used = [e.value for e in entries if e.used]
    return {"twin": str(folder), "target": "points" if points else "mesh", "at": at.tolist(),
            "point": point.tolist(), "distance": float(lengths(point - at)[0]), "normal": normal.tolist(),
            "units": "raw" if survey.values == "raw" else "C", **({"around": around} if around else {}),
            "views_used": len(used), "median": float(np.median(used)) if used else None,
            "entries": [asdict(e) for e in entries],
            **({"point_crs": to_crs.apply(point[None])[0].tolist(), "crs": geo.get("crs", "")} if to_crs else {})}


def point_twin_profile(scene, obj, point):
    """Blender's Point Profile on a point twin object: run_profile on the folder it came from, at the
    point nearest to `point`; the chart image and the scene's JSON copy as for a mesh."""
    from ..inspection.profile import ProfileEntry, profile_chart
    from ..scene.point_profile import CHART_IMAGE
    from ..scene.review import chart_image

    folder = obj.get("thermal_twin_folder")
    if not folder:
        raise InputError(f"{obj.name!r} does not say which point twin folder it came from (Add Point Twin again)")
    result = run_profile(ProfileRequest(Path(folder), ",".join(repr(float(c)) for c in point)))
    entries = [ProfileEntry(**{**e, "pixel": tuple(e["pixel"]) if e["pixel"] else None}) for e in result["entries"]]
    chart_image(CHART_IMAGE, profile_chart(entries, unit=result["units"]))
    scene.thermal["profile_json"] = json.dumps([vars(e) for e in entries])
    return entries
