"""The files an inspection hands over, beside report.json: components.csv, report.html, twin.glb,
and an IFC with Pset_ThermalInspection (a copy of the source IFC when components came from one)."""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import bpy
import numpy as np

from .. import __version__
from ..base.errors import InputError
from ..geo.georeference import add_crs_coordinates
from ..io.colormaps import table
from ..report.html import write_components_csv, write_html
from ..report.ifc import pset_values, require_ifcopenshell, write_minimal, write_with_psets
from . import georeference
from .components import records
from .mesh_arrays import component_meshes, triangle_components, triangle_uvs, world_triangles
from .projectors import projectors
from .viewer_export import export_false_colour_glb


def inspection_report(found, units: str, scene) -> dict:
    """The report sections every inspection has: coverage, components, anomalies, versions."""
    seen = np.isfinite(found.temperature)
    return {
        "units": units,
        "coverage": {"texels_on_charts": int(len(seen)), "texels_seen": int(seen.sum()),
                     "fraction_seen": float(seen.mean()) if len(seen) else 0.0,
                     "area_m2": float(found.area.sum()), "area_seen_m2": float(found.area[seen].sum())},
        "components": found.statistics,
        "component_table": [c.to_dict() for c in records(scene)],
        "anomalies": [a.to_dict() for a in found.anomalies],
        "emissivity": found.emissivity,
        "boundary_margin_m": found.boundary_margin_m,
        "extremes_min_views": found.extremes_min_views,
        "versions": {"thermal_twin": __version__, "blender": bpy.app.version_string, "python": sys.version.split()[0],
                     "numpy": np.__version__, "platform": platform.platform()},
    }


def survey_date(date: str | None) -> dict:
    return {"survey_date": date or time.strftime("%Y-%m-%d"),
            "survey_date_source": "survey file" if date else 'processing date (set date = "YYYY-MM-DD")'}


def crs_extras(geo: dict | None) -> dict | None:
    """The glTF node extras of a georeferenced twin (its CRS and the offset its coordinates lack)."""
    return {"thermal_crs": geo["crs"], "thermal_local_offset": list(geo["local_offset"])} if geo else None


def write_viewer_glb(out: Path, target, uv_name: str, temp_img, vmin: float, vmax: float, geo: dict | None) -> str:
    """twin.glb (the false-colour mesh for viewers) into `out`; what it holds. geo: the report's
    georeference (its CRS goes into the node's extras where the scene is placed in it)."""
    geo = geo if georeference.placed(bpy.context.scene) else None
    return export_false_colour_glb(Path(out) / "twin.glb", target, temp_img, vmin, vmax, uv_name, crs_extras(geo))


def write_deliverables(out: Path, target, uv_name: str, report: dict, temp_img, views_img,
                       glb: str | None = None) -> dict:
    """{file name: what it holds, or why it was skipped}. glb: what twin.glb holds when it was
    written already (write_viewer_glb), else it is written here."""
    out = Path(out)
    files = {}
    add_crs_coordinates(report)
    write_components_csv(out / "components.csv", report)
    files["components.csv"] = "per-component statistics"
    write_html(out / "report.html", report, out / "preview.png", views_img, twin_3d(target, uv_name, report, temp_img))
    files["report.html"] = "self-contained report"
    vmin, vmax = report["value_range_2_98"]
    files["twin.glb"] = glb if glb is not None else write_viewer_glb(out, target, uv_name, temp_img, vmin, vmax,
                                                                     report.get("georeference"))
    try:
        require_ifcopenshell()
    except InputError as exc:
        files["inspection.ifc"] = f"skipped: {exc}"
        return files
    files["inspection.ifc"] = write_inspection_ifc(out / "inspection.ifc", target, report)
    return files


def twin_3d(target, uv_name: str, report: dict, temp_img) -> dict:
    """The report's 3D view of the twin: its triangles in world space (the frame the GLB uses),
    UVs, components, the temperature texture and the anomalies (report_viewer.viewer_payload)."""
    from ..report.svg_charts import component_styles
    from ..report.viewer import viewer_payload
    from .false_colour import scene_colormap

    vertices, triangles = world_triangles(target)
    names = {c.id: c.name for c in records(bpy.context.scene)}
    vmin, vmax = report["value_range_2_98"]
    anomalies = report.get("anomalies", [])
    placed = georeference.root(bpy.context.scene)
    if placed is not None:  # the mesh is in the CRS (less the local offset), the centroids are not
        m = np.array(placed.matrix_world, np.float64)
        anomalies = [{**a, "centroid": list(m[:3, :3] @ np.asarray(a["centroid"], float) + m[:3, 3])}
                     for a in anomalies]
    payload = viewer_payload(vertices, triangles, triangle_uvs(target, uv_name), triangle_components(target),
                             np.asarray(temp_img, np.float32), names, component_styles(report["components"]),
                             anomalies, report.get("units", "C"), vmin, vmax, table(scene_colormap()))
    centres = [np.array(o.matrix_world.translation) for o in projectors(bpy.context.scene)]
    if centres:  # the first view looks from where the thermal cameras were, as preview.png does
        payload["meta"]["home_from"] = [float(c) for c in np.mean(centres, axis=0) - payload["meta"]["centre"]]
    return payload


def write_inspection_ifc(path: Path, target, report: dict) -> str:
    """The source IFC (scene.thermal.ifc_path) with a property set per tagged element, or a
    minimal IFC4 with one IfcBuildingElementProxy per component."""
    scene = bpy.context.scene
    comps = records(scene)
    date = report["survey_date"]
    psets = {c.name: pset_values(report["components"].get(c.name, {}),
                                 [a for a in report["anomalies"] if a["component"] == c.name], date) for c in comps}
    source = bpy.path.abspath(scene.thermal.ifc_path) if scene.thermal.ifc_path else ""
    by_guid = {c.ifc_guid: psets[c.name] for c in comps if c.ifc_guid}
    if source and by_guid:
        write_with_psets(source, path, by_guid)
        return f"copy of {Path(source).name} with Pset_ThermalInspection on {len(by_guid)} elements"
    geo = report.get("georeference") if georeference.placed(scene) else None
    written = write_minimal(path, comps, psets, component_meshes(target, comps), report.get("name") or "Thermal Twin",
                            geo)
    note = (f", its geometry decimated from {written['from_triangles']:,} to {written['triangles']:,} triangles "
            f"(vertex clustering, {written['cell']:.3g} units)" if written["cell"] is not None else "")
    return f"minimal IFC4, one IfcBuildingElementProxy per component ({len(comps)}){note}"
