"""A point twin in Blender: the cloud as one mesh of vertices drawn as points (geometry nodes), its
thermal fields (temperature_c, views, std_c, raw) as point attributes, in false colour through
the same colour-map table as the mesh review (the scene's colour map, the report's 2-98 % range)."""

import bpy
import numpy as np

from .collections import kind_collection
from .false_colour import false_colour_ramp
from .materials import emit, node_material
from .point_cloud import points_node_group
from .transaction import atomic

POINT_TWIN_MATERIAL = "Thermal Point Twin"
POINT_TWIN_GROUP = "Thermal Point Twin Points"
COLLECTION = "Point Twins"


def point_twin_material(field: str, vmin: float, vmax: float):
    mat = node_material(POINT_TWIN_MATERIAL, reuse=True)
    attr = mat.node_tree.nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = field
    remap, ramp = false_colour_ramp(mat.node_tree, attr.outputs["Fac"], "Range")
    remap.inputs["From Min"].default_value = vmin
    remap.inputs["From Max"].default_value = vmax
    emit(mat, ramp.outputs["Color"])
    mat["thermal_range"] = (float(vmin), float(vmax))
    mat["thermal_field"] = field
    return mat


def create_point_twin(name: str, xyz: np.ndarray, fields: dict, vmin: float, vmax: float, radius: float):
    """The object (all or nothing), in the Point Twins collection, coloured by temperature_c (or
    raw when the twin is uncalibrated)."""
    shown = "temperature_c" if "temperature_c" in fields else "raw"
    with atomic() as txn:
        mesh = txn.track(bpy.data.meshes.new(name))
        mesh.vertices.add(len(xyz))
        mesh.vertices.foreach_set("co", np.asarray(xyz, np.float32).ravel())
        for field, values in fields.items():
            values = np.asarray(values)
            kind = "INT" if values.dtype.kind in "iu" else "FLOAT"
            attr = mesh.attributes.new(field, kind, "POINT")
            attr.data.foreach_set("value", values.astype(np.int32 if kind == "INT" else np.float32))
        mesh.update()
        obj = txn.track(bpy.data.objects.new(name, mesh))
        kind_collection(COLLECTION, txn).objects.link(obj)
        mod = obj.modifiers.new("Points", "NODES")
        mod.node_group = points_node_group(POINT_TWIN_GROUP, point_twin_material(shown, vmin, vmax), txn)
        mod[mod.node_group.interface.items_tree["Radius"].identifier] = float(radius)
        obj["thermal_point_twin"] = True
        obj["thermal_range"] = (float(vmin), float(vmax))
    return obj


def import_point_twin(folder):
    """A point twin folder (points.ply and report.json, as `thermal bake` writes them) as an object."""
    from pathlib import Path

    from ..base.errors import InputError
    from ..io.json_files import read_json
    from ..io.outputs import require_complete
    from ..io.point_clouds import read_cloud

    folder = Path(folder)
    if folder.is_file():
        folder = folder.parent
    require_complete(folder)
    ply, report_path = folder / "points.ply", folder / "report.json"
    if not ply.is_file() or not report_path.is_file():
        raise InputError("not a point twin folder (points.ply and report.json, from thermal bake with "
                         "[bake] target = 'points')", folder)
    report = read_json(report_path, what="point twin's report.json")
    cloud = read_cloud(ply)
    fields = {k: cloud.attributes[k] for k in ("temperature_c", "raw", "views", "std_c") if k in cloud.attributes}
    vmin, vmax = report.get("value_range_2_98", [0.0, 1.0])
    spacing = float(report.get("points", {}).get("median_spacing", 0.01))
    obj = create_point_twin(report.get("name") or folder.name, cloud.xyz, fields, vmin, vmax, 0.5 * spacing)
    obj["thermal_twin_folder"] = str(folder.resolve())  # Point Profile reads the twin's survey and views
    if report.get("anomalies"):  # the list and a marker at each centroid, as for a mesh twin
        from ..inspection.anomalies import Anomaly
        from .anomaly_markers import show_anomalies

        show_anomalies(bpy.context.scene, [Anomaly.from_dict(a) for a in report["anomalies"]],
                       report.get("units", "C"))
    return obj
