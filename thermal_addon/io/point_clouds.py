"""Point-cloud files: PLY (plyfile) and LAS/LAZ (laspy, LAZ through lazrs), read and written with
every attribute of the input kept, and the thermal scalar fields added; E57 scans (pye57) read,
every scan moved by its own pose into the file's frame.

A cloud is positions (float64: LAS coordinates are scaled integers around large offsets, which
float32 would round to centimetres), optional normals, the input's own per-point attributes,
and its CRS (LAS: the WKT or GeoTIFF keys laspy parses; PLY has none).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..base.errors import InputError
from ..base.packages import missing_package

CLOUD_SUFFIXES = (".ply", ".las", ".laz", ".e57")
E57_FIELDS = {"intensity": "intensity", "colorRed": "red", "colorGreen": "green", "colorBlue": "blue"}
NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
# the scalar fields a point twin adds (CloudCompare shows PLY vertex properties under these names)
TEMPERATURE_FIELD = "temperature_c"
VIEWS_FIELD = "views"
STD_FIELD = "std_c"
RAW_FIELD = "raw"
APPARENT_FIELD = "apparent_c"  # before the emissivity correction, when one was applied
COMPONENT_FIELD = "component"  # the component id (report.json's component_table)


@dataclass
class PointCloud:
    path: Path
    xyz: np.ndarray  # (n, 3) float64
    normals: np.ndarray | None = None  # (n, 3) unit vectors, when the file has them
    attributes: dict = field(default_factory=dict)  # name -> (n,) array: the input's own fields
    crs: str | None = None  # WKT of the file's CRS (LAS), None when it has none
    source: object = None  # the reader's own object (laspy's LasData), to write LAS back alike
    notes: list = field(default_factory=list)  # what reading left out, for the run's warnings

    def __len__(self):
        return len(self.xyz)


def _require(module: str, what: str, package: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputError(missing_package(what, package, package, bundled=True)) from None


def read_cloud(path) -> PointCloud:
    path = Path(path)
    if not path.is_file():
        raise InputError("point cloud not found", path)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        cloud = _read_ply(path)
    elif suffix in (".las", ".laz"):
        cloud = _read_las(path)
    elif suffix == ".e57":
        cloud = _read_e57(path)
    else:
        raise InputError(f"unknown point-cloud format {suffix!r} (use {', '.join(CLOUD_SUFFIXES)})", path)
    if not len(cloud.xyz):
        raise InputError("the point cloud has no points", path)
    bad = ~np.all(np.isfinite(cloud.xyz), axis=1)
    if bad.any():
        raise InputError(f"{int(bad.sum())} of {len(cloud.xyz)} points have NaN or infinite coordinates "
                         f"(the first is point {int(np.flatnonzero(bad)[0])})", path)
    if cloud.normals is not None:
        length = np.linalg.norm(cloud.normals, axis=1)
        good = np.isfinite(length) & (length > 1e-12)
        if good.mean() < 0.99:  # a file with a normal field that is mostly empty: estimate them
            cloud.normals = None
        else:
            cloud.normals = np.where(good[:, None], cloud.normals / np.where(good, length, 1.0)[:, None], np.nan)
    return cloud


def _read_ply(path: Path) -> PointCloud:
    plyfile = _require("plyfile", "Reading PLY point clouds", "plyfile")
    try:
        ply = plyfile.PlyData.read(str(path))
    except Exception as exc:  # plyfile raises its own and struct/value errors on damaged files
        raise InputError(f"not a readable PLY file ({exc})", path) from None
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise InputError(f"the PLY file has no vertex element (it has {', '.join(names) or 'none'})", path)
    vertex = ply["vertex"].data
    props = list(vertex.dtype.names or ())
    if not {"x", "y", "z"} <= set(props):
        raise InputError(f"the PLY vertices have no x, y, z (they have {', '.join(props)})", path)
    xyz = np.column_stack([np.asarray(vertex[c], np.float64) for c in "xyz"])
    normals = None
    used = {"x", "y", "z"}
    for trio in NORMAL_NAMES:
        if set(trio) <= set(props):
            normals = np.column_stack([np.asarray(vertex[c], np.float64) for c in trio])
            used |= set(trio)
            break
    # list properties (plyfile gives them as object arrays) have no place in a point's scalar
    # fields, nor a type in the PLY a twin writes: left out, and said so
    lists = [p for p in props if p not in used and vertex[p].dtype.kind not in "fiub"]
    attributes = {p: np.asarray(vertex[p]) for p in props if p not in used and p not in lists and vertex[p].ndim == 1}
    notes = [f"{path.name}: the vertex properties {', '.join(lists)} are lists (or not numbers), so the point "
             "twin leaves them out"] if lists else []
    return PointCloud(path, xyz, normals, attributes, None, ply, notes)


def _read_las(path: Path) -> PointCloud:
    laspy = _require("laspy", "Reading LAS/LAZ point clouds", "laspy")
    try:
        with laspy.open(str(path)) as reader:
            _check_point_count(path, reader.header)
        las = laspy.read(str(path))
    except laspy.errors.LaspyException as exc:
        raise InputError(f"not a readable LAS/LAZ file ({exc})", path) from None
    except (OSError, ValueError, EOFError, RuntimeError) as exc:  # RuntimeError: lazrs.LazrsError (a cut LAZ)
        raise InputError(f"not a readable LAS/LAZ file ({exc})", path) from None
    xyz = np.column_stack([np.asarray(las.x, np.float64), np.asarray(las.y, np.float64),
                           np.asarray(las.z, np.float64)])
    dims = list(las.point_format.dimension_names)
    normals = None
    for trio in NORMAL_NAMES:
        if set(trio) <= set(dims):
            normals = np.column_stack([np.asarray(las[c], np.float64) for c in trio])
            break
    skip = {"X", "Y", "Z"}
    attributes = {d: np.asarray(las[d]) for d in dims if d not in skip}
    crs = None
    try:
        parsed = las.header.parse_crs()
        crs = parsed.to_wkt() if parsed is not None else None
    except Exception:  # parse_crs needs pyproj; without it (or with odd VLRs) the CRS stays in the VLRs we copy
        crs = None
    return PointCloud(path, xyz, normals, attributes, crs, las)


def _check_point_count(path: Path, header) -> None:
    """The header's point count against the bytes the file has for points, before laspy allocates
    them (a damaged count of 2^32 - 1 is 146 GB): LAS holds point_size bytes a point, LAZ at
    least a bit a point."""
    count = int(header.point_count)
    available = max(path.stat().st_size - int(header.offset_to_point_data), 0)
    size = int(header.point_format.size)
    compressed = bool(header.are_points_compressed)
    needed = count / 8 if compressed else count * size
    if needed > available:
        raise InputError(f"its header says {count:,} points, {'at least ' if compressed else ''}{needed:,.0f} bytes, "
                         f"but the file holds {available:,} bytes of points: the file is cut short or its header is "
                         "damaged", path)


def _read_e57(path: Path) -> PointCloud:
    pye57 = _require("pye57", "Reading E57 point clouds", "pye57")
    try:
        e57 = pye57.E57(str(path))
        xyz, attributes = [], {}
        for k in range(e57.scan_count):
            present = set(e57.get_header(k).point_fields)
            if not {"cartesianX", "cartesianY", "cartesianZ"} <= present:
                raise ValueError(f"scan {k} has no Cartesian coordinates (spherical-only scans are not read)")
            scan = e57.read_scan(k, ignore_missing_fields=True, intensity="intensity" in present,
                                 colors="colorRed" in present, transform=True)
            xyz.append(np.column_stack([scan["cartesianX"], scan["cartesianY"], scan["cartesianZ"]]))
            for key, name in E57_FIELDS.items():
                if key in scan:
                    attributes.setdefault(name, []).append(np.asarray(scan[key]))
            attributes.setdefault("scan", []).append(np.full(len(xyz[-1]), k, np.int32))
    except Exception as exc:  # libE57's exceptions carry their own types
        raise InputError(f"not a readable E57 file ({exc})", path) from None
    if not xyz:
        return PointCloud(path, np.zeros((0, 3)))
    n = sum(len(x) for x in xyz)
    kept = {name: np.concatenate(parts) for name, parts in attributes.items() if sum(map(len, parts)) == n}
    return PointCloud(path, np.concatenate(xyz).astype(np.float64), None, kept)


def write_ply(path, cloud: PointCloud, fields: dict):
    """Binary PLY: x, y, z (double), the input's own vertex properties, then `fields` (float32 or
    int32) as vertex properties, written atomically."""
    plyfile = _require("plyfile", "Writing PLY point clouds", "plyfile")
    from .outputs import atomic_path

    columns = [("x", cloud.xyz[:, 0]), ("y", cloud.xyz[:, 1]), ("z", cloud.xyz[:, 2])]
    if cloud.normals is not None:
        columns += [(n, cloud.normals[:, k]) for k, n in enumerate(NORMAL_NAMES[0])]
    columns += [(name, values) for name, values in cloud.attributes.items() if name not in fields]
    columns += list(fields.items())
    dtype = [(name, _ply_dtype(np.asarray(values).dtype)) for name, values in columns]
    data = np.empty(len(cloud.xyz), dtype=dtype)
    for name, values in columns:
        data[name] = values
    element = plyfile.PlyElement.describe(data, "vertex")
    with atomic_path(Path(path)) as tmp:
        plyfile.PlyData([element], text=False, byte_order="<",
                        comments=["Thermal Twin point twin"]).write(str(tmp))


def _ply_dtype(dtype: np.dtype) -> str:
    if dtype.kind == "f":
        return "f8" if dtype.itemsize == 8 else "f4"
    if dtype.kind in "iu":
        return {1: "i1", 2: "i2", 4: "i4", 8: "i4"}[dtype.itemsize] if dtype.kind == "i" else \
            {1: "u1", 2: "u2", 4: "u4", 8: "u4"}[dtype.itemsize]
    if dtype.kind == "b":
        return "u1"
    raise ValueError(f"no PLY type for {dtype}")


def write_las(path, cloud: PointCloud, fields: dict, georeference=None):
    """LAS/LAZ (by the suffix): the input LAS (its points, header, VLRs and CRS) with `fields` as
    extra-bytes dimensions (float32 or int32), or a new LAS 1.4 (point format 6, 1 mm scale) offset
    to the cloud's corner.

    georeference: (transform, crs) with transform a georeference.Similarity into the pyproj crs:
    a new LAS in the CRS (full coordinates: LAS keeps them as 1 mm integers about a whole-metre
    offset), its CRS in the WKT VLR, with the input's classification, intensity and colours."""
    laspy = _require("laspy", "Writing LAS/LAZ point clouds", "laspy")
    from .outputs import atomic_path

    las = cloud.source if isinstance(cloud.source, laspy.LasData) and georeference is None else None
    if las is None:
        xyz = cloud.xyz if georeference is None else georeference[0].apply(cloud.xyz)
        header = laspy.LasHeader(point_format=7 if {"red", "green", "blue"} <= set(cloud.attributes) else 6,
                                 version="1.4")
        header.offsets = np.floor(xyz.min(axis=0))
        header.scales = np.array([0.001, 0.001, 0.001])
        if georeference is not None:
            header.add_crs(georeference[1])
        las = laspy.LasData(header)
        las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        for name in ("classification", "intensity", "red", "green", "blue"):
            if name in cloud.attributes and name in las.point_format.dimension_names:
                las[name] = np.asarray(cloud.attributes[name]).astype(las[name].dtype)
    existing = set(las.point_format.dimension_names)
    las.add_extra_dims([laspy.ExtraBytesParams(name=name, type=np.asarray(values).dtype.str.lstrip("<|"))
                        for name, values in fields.items() if name not in existing])
    for name, values in fields.items():
        las[name] = values
    with atomic_path(Path(path)) as tmp:
        las.write(str(tmp), do_compress=Path(path).suffix.lower() == ".laz")
