"""IFC hand-off through ifcopenshell (bundled in the extension zips; pinned in requirements.txt).

Reading: one triangulated shape per IfcElement (world coordinates, metres), GlobalId and class
kept, so components tagged from IFC can be written back to the same elements. Writing: a copy of
the source IFC with the property set Pset_ThermalInspection on each inspected element, or, when
the components did not come from IFC, a minimal IFC4 file with one IfcBuildingElementProxy per
component (its faces as a mesh representation, the same property set).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.errors import InputError
from ..base.packages import missing_package
from ..io.outputs import atomic_path

PSET = "Pset_ThermalInspection"
IFC_MAX_TRIANGLES = 100_000  # the minimal IFC's geometry, all components together (write_minimal)
CLASS_TYPES = {"IfcWall": "wall", "IfcWallStandardCase": "wall", "IfcCurtainWall": "wall", "IfcWindow": "window",
               "IfcDoor": "door", "IfcRoof": "roof", "IfcRailing": "balcony", "IfcGeographicElement": "ground"}


def require_ifcopenshell():
    try:
        import ifcopenshell  # noqa: F401
        import ifcopenshell.api  # noqa: F401
        import ifcopenshell.geom  # noqa: F401
    except ImportError:
        raise InputError(missing_package("IFC", "ifcopenshell", "ifcopenshell", bundled=True)) from None


@dataclass
class Element:
    guid: str
    ifc_class: str
    name: str
    vertices: np.ndarray  # (n, 3) world metres
    triangles: np.ndarray  # (m, 3)

    @property
    def type(self) -> str:
        return CLASS_TYPES.get(self.ifc_class, "other")


def read_elements(path) -> list[Element]:
    """Every IfcElement with geometry; elements without a body shape are skipped."""
    require_ifcopenshell()
    import ifcopenshell.geom

    path = Path(path)
    model = ifcopenshell_open(path)
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    out = []
    for element in model.by_type("IfcElement"):
        if element.is_a("IfcOpeningElement") or element.is_a("IfcFeatureElement") or not element.Representation:
            continue
        try:
            shape = ifcopenshell.geom.create_shape(settings, element)
        except RuntimeError:
            continue  # no body geometry the kernel can build
        verts = np.asarray(shape.geometry.verts, np.float64).reshape(-1, 3)
        tris = np.asarray(shape.geometry.faces, np.int64).reshape(-1, 3)
        if len(tris):
            out.append(Element(element.GlobalId, element.is_a(), element.Name or element.GlobalId, verts, tris))
    if not out:
        raise InputError("the IFC file has no elements with geometry", path)
    return out


def pset_values(stats: dict, anomalies: list, date: str) -> dict:
    """Pset_ThermalInspection of one component from its statistics and anomalies."""
    values = {"ObservedFraction": float(stats.get("observed_fraction", 0.0)), "AnomalyCount": len(anomalies),
              "AnomalyArea": float(sum(a["area_m2"] for a in anomalies)), "SurveyDate": date}
    for key, prop in (("mean_c", "MeanTemperature"), ("min_c", "MinTemperature"), ("max_c", "MaxTemperature"),
                      ("p95_c", "P95Temperature")):
        if key in stats:
            values[prop] = float(stats[key])
    return values


def write_with_psets(source, dst, psets_by_guid: dict):
    """A copy of the source IFC with Pset_ThermalInspection on each element named by GlobalId."""
    require_ifcopenshell()

    model = ifcopenshell_open(source)
    for guid, values in psets_by_guid.items():
        try:
            element = model.by_guid(guid)
        except RuntimeError:
            raise InputError(f"element {guid} is not in this IFC file", source) from None
        _set_pset(model, element, values)
    _write(model, dst)


def ifcopenshell_open(path):
    import ifcopenshell

    try:
        return ifcopenshell.open(str(path))
    except Exception as exc:  # ifcopenshell raises its own error types for unreadable files
        raise InputError(f"not a readable IFC file: {exc}", path) from None


def decimated_geometry(geometry_by_name: dict, max_triangles: int = IFC_MAX_TRIANGLES):
    """(geometry_by_name with at most about max_triangles in all, the triangles there were, the
    clustering cell or None): each component's share of the budget by vertex clustering
    (viewer.decimate, what report.html's page does), its unused vertices dropped."""
    from .viewer import decimate

    total = sum(len(tris) for _, tris in geometry_by_name.values())
    if total <= max_triangles:
        return geometry_by_name, total, None
    out, cell = {}, 0.0
    for name, (verts, tris) in geometry_by_name.items():
        verts, tris = np.asarray(verts, np.float64), np.asarray(tris, np.int64)
        if not len(tris):
            out[name] = (verts, tris)
            continue
        kept_verts, kept_tris, _, size = decimate(verts, tris, max(4, int(max_triangles * len(tris) / total)))
        out[name], cell = (kept_verts, kept_tris), max(cell, size)
    return out, total, cell


def write_minimal(dst, components: list, psets_by_name: dict, geometry_by_name: dict, name: str = "Thermal Twin",
                  georeference: dict | None = None, max_triangles: int = IFC_MAX_TRIANGLES) -> dict:
    """IFC4 with one IfcBuildingElementProxy per component (geometry_by_name: (vertices, triangles)),
    their geometry decimated to about max_triangles in all where it has more (a dense surface of
    two million faces took 143 s through ifcopenshell's entities, and a BIM model has no use for
    the texels' detail: the statistics in the property sets are the full twin's). Returns what
    was written: {"triangles", "from_triangles", "cell"} (cell None: not decimated).

    georeference: {"crs": "EPSG:n" or a name, "crs_name", "local_offset": (E, N, H)} when the
    geometry is in the CRS less that offset: an IfcProjectedCRS and an IfcMapConversion that adds
    it back (no rotation: the similarity is already in the vertices; its Scale takes the file's
    length unit, millimetres, to the CRS's metres, as IFC4 defines it)."""
    require_ifcopenshell()
    import ifcopenshell.util.unit
    from ifcopenshell.api import aggregate, context, geometry, project, root, spatial, unit
    from ifcopenshell.api import georeference as geo_api

    geometry_by_name, from_triangles, cell = decimated_geometry(geometry_by_name, max_triangles)
    model = project.create_file(version="IFC4")
    root.create_entity(model, ifc_class="IfcProject", name=name)
    unit.assign_unit(model)
    unit_scale = float(ifcopenshell.util.unit.calculate_unit_scale(model))  # metres per file length unit
    model_context = context.add_context(model, context_type="Model")
    body = context.add_context(model, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW",
                               parent=model_context)
    site = root.create_entity(model, ifc_class="IfcSite", name="Site")
    building = root.create_entity(model, ifc_class="IfcBuilding", name=name)
    aggregate.assign_object(model, products=[site], relating_object=model.by_type("IfcProject")[0])
    aggregate.assign_object(model, products=[building], relating_object=site)
    for comp in components:
        proxy = root.create_entity(model, ifc_class="IfcBuildingElementProxy", name=comp.name)
        proxy.ObjectType = comp.type
        mesh = geometry_by_name.get(comp.name)
        if mesh is not None and len(mesh[1]):
            rep = _triangulated(model, body, *mesh, unit_scale)
            geometry.assign_representation(model, product=proxy, representation=rep)
        spatial.assign_container(model, products=[proxy], relating_structure=building)
        if comp.name in psets_by_name:
            _set_pset(model, proxy, psets_by_name[comp.name])
    if georeference is not None:
        e, n, h = (float(v) for v in georeference["local_offset"])
        geo_api.add_georeferencing(model, name=georeference["crs"])
        geo_api.edit_georeferencing(
            model, projected_crs={"Name": georeference["crs"], "Description": georeference.get("crs_name", "")},
            coordinate_operation={"Eastings": e, "Northings": n, "OrthogonalHeight": h, "XAxisAbscissa": 1.0,
                                  "XAxisOrdinate": 0.0, "Scale": unit_scale})
    _write(model, dst)
    return {"triangles": int(sum(len(t) for _, t in geometry_by_name.values())), "from_triangles": int(from_triangles),
            "cell": cell}


def _triangulated(model, body, vertices, triangles, unit_scale: float):
    """An IfcShapeRepresentation holding one IfcTriangulatedFaceSet of the triangles (IFC4's
    tessellated mesh: a point list and one index list, where ifcopenshell's add_mesh_representation
    makes an IfcPolygonalFaceSet with an IfcIndexedPolygonalFace entity per triangle, which took
    most of a 100,000-triangle file's writing). vertices in metres; unit_scale: metres per the
    file's length unit."""
    coordinates = (np.asarray(vertices, np.float64) / unit_scale).tolist()
    points = model.create_entity("IfcCartesianPointList3D", CoordList=coordinates)
    faces = model.create_entity("IfcTriangulatedFaceSet", Coordinates=points,
                                CoordIndex=(np.asarray(triangles, np.int64) + 1).tolist())  # IFC counts from 1
    return model.create_entity("IfcShapeRepresentation", ContextOfItems=body,
                               RepresentationIdentifier=body.ContextIdentifier, RepresentationType="Tessellation",
                               Items=[faces])


def read_psets(path) -> dict:
    """{GlobalId: (name, Pset_ThermalInspection values)} of a written file (for checks and tests)."""
    require_ifcopenshell()
    import ifcopenshell.util.element

    model = ifcopenshell_open(path)
    out = {}
    for element in model.by_type("IfcElement"):
        pset = ifcopenshell.util.element.get_pset(element, PSET)
        if pset:
            out[element.GlobalId] = (element.Name, {k: v for k, v in pset.items() if k != "id"})
    return out


def _set_pset(model, element, values):
    """Pset_ThermalInspection on the element with these values (the existing one updated, if any)."""
    import ifcopenshell.util.element
    from ifcopenshell.api import pset as pset_api

    existing = ifcopenshell.util.element.get_pset(element, PSET)
    pset = model.by_id(existing["id"]) if existing else pset_api.add_pset(model, product=element, name=PSET)
    pset_api.edit_pset(model, pset=pset, properties=values)


def _write(model, dst):
    dst = Path(dst)
    with atomic_path(dst) as tmp:
        model.write(str(tmp))
