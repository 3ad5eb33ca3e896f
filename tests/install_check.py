"""Run in a fresh process with BLENDER_USER_RESOURCES set: install the zip, enable, disable, enable,
then use the installed extension as a Blender user would, with no venv package but bpy and numpy
(which Blender ships) importable: an operator, a bake, the report, the IFC export, a DJI R-JPEG.

Prints one JSON line with what it saw; test_extension_install.py asserts on it.
"""

import importlib.abc
import importlib.machinery
import json
import os
import sys
from pathlib import Path

import bpy
import numpy as np

MODULE = "bl_ext.user_default.thermal_twin"
# every package the project may import from the venv; the installed extension must bring its own
HIDDEN = {"pycolmap", "cv2", "trimesh", "embreex", "scipy", "matplotlib", "ifcopenshell", "shapely", "lark",
          "isodate", "pyparsing", "dateutil", "tzdata", "typing_extensions", "PIL", "dask", "distributed",
          "jsonschema", "dji_thermal_cli", "flyr", "plyfile", "laspy", "lazrs", "pyproj", "pye57",
          "pyquaternion", "rasterio", "affine", "attr", "attrs", "certifi", "click", "cligj", "click_plugins", "h5py",
          "numba", "llvmlite"}


class OnlyTheExtensionsWheels(importlib.abc.MetaPathFinder):
    """Imports of HIDDEN packages resolve inside the extension's unpacked wheels or fail."""

    def __init__(self, site: Path):
        self.site = str(site)

    def find_spec(self, name, path=None, target=None):
        if "." in name or name not in HIDDEN:
            return None  # submodules follow their package's own __path__
        # the search Python would make, over the path entries inside the extension's wheels only
        # (OpenCV's loader puts its own folder on sys.path to import its binary as "cv2" again)
        inside = [p for p in sys.path if p.startswith(self.site)] or [self.site]
        spec = importlib.machinery.PathFinder.find_spec(name, inside)
        if spec is None:
            raise ModuleNotFoundError(f"No module named {name!r} in the extension's wheels", name=name)
        return spec


def registered(names):
    return {name: hasattr(bpy.types, name) for name in names}


def cli_registered():
    module = sys.modules.get(MODULE + ".thermal_addon.app.cli")
    return bool(module and module.blender_command_registered())


def use_the_installed_extension(tiny_survey: str, dji_image: str, work: Path) -> dict:
    import importlib

    cli = importlib.import_module(MODULE + ".thermal_addon.app.cli")
    images = importlib.import_module(MODULE + ".thermal_addon.io.thermal_images")
    errors = importlib.import_module(MODULE + ".thermal_addon.base.errors")
    seen = {}
    out = work / "twin"
    seen["bake"] = cli.main(["bake", tiny_survey, "--out", str(out), "--resolution", "64", "--no-cache"])
    seen["bake_files"] = sorted(p.name for p in out.iterdir())
    # the projection engine's compiled loops: numba and llvmlite from the zip
    fast = work / "twin_projection"
    seen["projection_bake"] = cli.main(["bake", tiny_survey, "--out", str(fast), "--resolution", "64", "--no-cache",
                                        "--engine", "projection"])
    seen["projection_kernels"] = json.loads((fast / "report.json").read_text()).get("kernels")
    import numba

    seen["numba_from"] = numba.__file__
    seen["report"] = cli.main(["report", str(out)])
    html = (out / "report.html").read_text()
    seen["report_images"] = html.count("data:image/png;base64,")
    seen["export_ifc"] = cli.main(["export", str(out), "--format", "ifc", "--out", str(work / "twin.ifc")])
    import ifcopenshell

    seen["ifcopenshell_from"] = ifcopenshell.__file__
    seen["ifc_proxies"] = len(ifcopenshell.open(str(work / "twin.ifc")).by_type("IfcBuildingElementProxy"))
    seen["dji_raw_shape"] = list(images.read_thermal(dji_image, "dji_rjpeg").shape)
    try:
        celsius = images.read_thermal(dji_image, "dji_rjpeg", rjpeg_celsius=True)
        import dji_thermal_cli

        seen["dji_celsius"] = {"from": dji_thermal_cli.__file__, "shape": list(celsius.shape),
                               "median": float(np.median(celsius)), "max": float(celsius.max())}
    except errors.InputError as exc:
        seen["dji_celsius"] = str(exc)
    seen.update(point_twins(cli, Path(tiny_survey).parent, work))
    import cv2
    import pycolmap

    seen["loaded_from"] = {"cv2": cv2.__file__, "pycolmap": pycolmap.__file__}
    try:
        import matplotlib  # noqa: F401

        seen["matplotlib"] = "importable"
    except ImportError:
        seen["matplotlib"] = "hidden"
    return seen


def point_twins(cli, tiny: Path, work: Path) -> dict:
    """A point twin of the tiny survey's COLMAP points (PLY out), then of the same points as a LAZ
    (laspy and lazrs from the zip): LAZ out with the thermal fields as extra bytes."""
    import laspy
    import plyfile

    seen = {}
    from point_surveys import tiny_point_survey  # tests/, this script's folder

    (work / "sparse.toml").write_text(tiny_point_survey(tiny))
    seen["point_bake"] = cli.main(["bake", str(work / "sparse.toml"), "--out", str(work / "sparse_twin")])
    ply = plyfile.PlyData.read(str(work / "sparse_twin" / "points.ply"))["vertex"].data
    seen["point_fields"] = sorted(ply.dtype.names)
    las = laspy.LasData(laspy.LasHeader(point_format=6, version="1.4"))
    las.header.scales = [1e-5, 1e-5, 1e-5]
    las.x, las.y, las.z = ply["x"], ply["y"], ply["z"]
    las.write(str(work / "cloud.laz"), do_compress=True)
    (work / "laz.toml").write_text(tiny_point_survey(tiny, work / "cloud.laz"))
    seen["laz_bake"] = cli.main(["bake", str(work / "laz.toml"), "--out", str(work / "laz_twin")])
    laz = laspy.read(str(work / "laz_twin" / "points.laz"))
    seen["laz_fields"] = sorted(laz.point_format.extra_dimension_names)
    # the LAZ holds the positions to 10 um: a point on a visibility threshold may flip, the rest agree
    seen["laz_agree"] = float(np.isclose(np.asarray(laz["temperature_c"]), ply["temperature_c"], atol=1e-3,
                                         equal_nan=True).mean())
    import pye57

    e57 = pye57.E57(str(work / "cloud.e57"), mode="w")
    e57.write_scan_raw({"cartesianX": np.asarray(ply["x"], float), "cartesianY": np.asarray(ply["y"], float),
                        "cartesianZ": np.asarray(ply["z"], float)})
    e57.close()
    (work / "e57.toml").write_text(tiny_point_survey(tiny, work / "cloud.e57"))
    seen["e57_bake"] = cli.main(["bake", str(work / "e57.toml"), "--out", str(work / "e57_twin")])
    seen["point_libraries"] = [plyfile.__file__, laspy.__file__, pye57.__file__]
    # a fixed georeference through pyproj (CRS names, from the zip's PROJ data)
    (work / "geo.toml").write_text(tiny_point_survey(tiny) + '[georeference]\ncrs = "EPSG:32633"\n'
                                   "transform = [[1, 0, 0, 500000], [0, 1, 0, 5400000], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    seen["georeference"] = cli.main(["georeference", str(work / "geo.toml")])
    import pyproj

    seen["pyproj_from"] = pyproj.__file__
    return seen


def orthomosaic(cli, tiny_survey: str, work: Path) -> dict:
    """A georeferenced bake of the tiny survey and its orthomosaic (rasterio and GDAL from the zip),
    by the command line and by the Blender operator on the saved .blend (placed in its CRS)."""
    import bpy
    import rasterio

    tiny = Path(tiny_survey).parent
    text = Path(tiny_survey).read_text()
    for key in ("colmap/sparse/0", "mesh.obj", "thermal"):
        text = text.replace(f'"{key}"', f'"{tiny / key}"')
    (work / "geo_mesh.toml").write_text(text + '\n[georeference]\ncrs = "EPSG:32633"\ntransform = [[1, 0, 0, 500000], '
                                        '[0, 1, 0, 5400000], [0, 0, 1, 0], [0, 0, 0, 1]]\n')
    seen = {"geo_bake": cli.main(["bake", str(work / "geo_mesh.toml"), "--out", str(work / "geo_twin"),
                                  "--resolution", "64", "--no-cache"])}
    seen["ortho"] = cli.main(["ortho", str(work / "geo_twin"), "--gsd", "0.05", "--out", str(work / "ortho.tif")])
    with rasterio.open(str(work / "ortho.tif")) as ds:
        seen["ortho_crs"] = ds.crs.to_epsg()
        seen["ortho_layout"] = ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT")
        seen["ortho_seen"] = float(np.isfinite(ds.read(1)).mean())
    seen["rasterio_from"] = rasterio.__file__
    bpy.ops.wm.open_mainfile(filepath=str(work / "geo_twin" / "thermal_twin.blend"))
    twin = next(o for o in bpy.context.scene.objects if o.type == "MESH" and o.data.uv_layers and o.parent)
    bpy.context.view_layer.objects.active = twin
    # the mosaic at the views' own GSD (the default), its holes filled from the projectors
    seen["ortho_operator"] = sorted(bpy.ops.thermal.write_ortho(filepath=str(work / "blender_ortho.tif")))
    return seen


def sequence(cli, plate_survey: str, work: Path) -> dict:
    """thermal sequence on the plate sample (h5py from the zip), then its twin scrubbed in Blender."""
    import bpy
    import h5py

    seen = {"sequence": cli.main(["sequence", plate_survey, "--out", str(work / "plate_out")])}
    seen["h5py_from"] = h5py.__file__
    with h5py.File(str(work / "plate_out" / "pos_1.h5"), "r") as f:
        seen["stack_shape"] = list(f["frames"].shape)
    seen["sequence_defects"] = len(json.loads((work / "plate_out" / "report.json").read_text())["defects"]
                                   .get("tsr_d2_max", []))
    bpy.ops.wm.read_homefile(use_empty=True)
    seen["sequence_twin"] = sorted(bpy.ops.thermal.add_sequence_twin(directory=str(work / "plate_out")))
    bpy.context.scene.frame_set(50)
    seen["sequence_shown"] = bpy.context.scene.thermal.last_result
    return seen


def main():
    import addon_utils  # Blender's scripts/modules are on sys.path only once bpy is imported

    zip_path, expected, castle, tiny_survey, dji_image, plate_survey = sys.argv[1:7]
    expected = json.loads(expected)
    user = Path(os.environ["BLENDER_USER_RESOURCES"])
    python = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    site = user / "extensions" / ".local" / "lib" / python / "site-packages"
    sys.meta_path.insert(0, OnlyTheExtensionsWheels(site))
    seen = {}
    result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    seen["install"] = sorted(result)
    seen["after_install"] = registered(expected)
    seen["cli_after_install"] = cli_registered()
    addon_utils.disable(MODULE, default_set=True)
    seen["after_disable"] = registered(expected)
    seen["cli_after_disable"] = cli_registered()
    addon_utils.enable(MODULE, default_set=True)
    seen["after_enable"] = registered(expected)
    seen["cli_after_enable"] = cli_registered()
    bpy.ops.wm.read_homefile(use_empty=True)
    seen["operator"] = sorted(bpy.ops.thermal.import_colmap(directory=castle))
    seen["cameras"] = len([o for o in bpy.data.objects if o.type == "CAMERA"])
    seen.update(use_the_installed_extension(tiny_survey, dji_image, Path.cwd()))
    import importlib

    cli = importlib.import_module(MODULE + ".thermal_addon.app.cli")
    seen.update(orthomosaic(cli, tiny_survey, Path.cwd()))
    seen.update(sequence(cli, plate_survey, Path.cwd()))
    seen["site"] = str(site)
    print("RESULT " + json.dumps(seen))


main()
