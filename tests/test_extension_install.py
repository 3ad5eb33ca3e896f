"""The path a user takes: build the zip, install it into an isolated Blender user folder, enable."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, dataset

pytestmark = pytest.mark.blender


def expected_classes():
    import thermal_twin.operators as operators
    import thermal_twin.panels as panels

    return [cls.__name__ for cls in operators.classes + panels.classes]


def _check_licences(clean, full):
    """Read back from the zips themselves: each manifest's licence and which wheels it carries."""
    import tomllib
    import zipfile

    def manifest_and_wheels(path):
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            manifest = tomllib.loads(z.read(next(n for n in names if n.endswith("blender_manifest.toml"))).decode())
        return manifest, [n for n in names if n.endswith(".whl")]

    m_clean, w_clean = manifest_and_wheels(clean)
    m_full, w_full = manifest_and_wheels(full)
    assert m_clean["license"] == ["SPDX:GPL-3.0-or-later"]
    assert not any("dji_thermal_cli" in w for w in w_clean + m_clean["wheels"])
    assert set(m_full["license"]) == {"SPDX:GPL-3.0-or-later", "SPDX:AGPL-3.0-only"}
    assert any("dji_thermal_cli" in w for w in w_full)
    # the zip holds the add-on, not the repository's test data
    with zipfile.ZipFile(clean) as z:
        assert not [n for n in z.namelist() if n.startswith(("datasets/", "tests/", "sample_scenes/"))]
    # every wheel the manifest lists is in the zip, and no other
    for manifest, wheels in ((m_clean, w_clean), (m_full, w_full)):
        assert {w.rsplit("/", 1)[-1] for w in wheels} == {w.rsplit("/", 1)[-1] for w in manifest["wheels"]}
    print(f"zip sizes: platform {clean.stat().st_size / 1e6:.1f} MB, full {full.stat().st_size / 1e6:.1f} MB")


def test_build_install_enable_disable_enable(tmp_path):
    out = tmp_path / "dist"
    build = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--out", str(out),
                            "--platforms", "linux-x64"], capture_output=True, text=True, timeout=1200)
    assert build.returncode == 0, build.stderr[-3000:]
    # two variants: the platform-clean zip (GPL-3.0-or-later, no AGPL package inside) and the full one
    (clean,) = out.glob("thermal_twin-*-linux_x64.zip")
    (zip_path,) = (out / "full").glob("thermal_twin-*-linux_x64.zip")
    _check_licences(clean, zip_path)
    names = expected_classes()
    assert "THERMAL_OT_import_colmap" in names and "VIEW3D_PT_thermal_survey" in names
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    dji = sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[0]
    from sample_scenes.plate import generate as plate

    plate.generate(tmp_path / "plate")
    run = subprocess.run([sys.executable, str(ROOT / "tests" / "install_check.py"), str(zip_path), json.dumps(names),
                          str(dataset("colmap_sceaux_castle", "bin")),
                          str(ROOT / "sample_scenes" / "tiny" / "pinhole" / "survey.toml"), str(dji),
                          str(tmp_path / "plate" / "survey.toml")],
                         capture_output=True, text=True, timeout=900, env=env, cwd=tmp_path)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("RESULT ")]
    assert run.returncode == 0 and lines, run.stdout[-2000:] + run.stderr[-3000:]
    seen = json.loads(lines[-1][len("RESULT "):])
    assert seen["install"] == ["FINISHED"]
    assert all(seen["after_install"].values()), seen["after_install"]
    assert not any(seen["after_disable"].values()), seen["after_disable"]
    assert all(seen["after_enable"].values()), seen["after_enable"]
    assert seen["cli_after_install"] and not seen["cli_after_disable"] and seen["cli_after_enable"]
    assert seen["operator"] == ["FINISHED"] and seen["cameras"] == 11
    # the bundled wheels were unpacked into the isolated user folder (a user's Blender has no venv)
    site = tmp_path / "user" / "extensions" / ".local" / "lib" / "python3.11" / "site-packages"
    for package in ("pycolmap", "cv2", "trimesh", "ifcopenshell", "shapely"):
        assert (site / package / "__init__.py").is_file(), package
    # ... and the extension works from them alone: no venv package but bpy and numpy could be imported
    assert all(path.startswith(str(site)) for path in seen["loaded_from"].values()), seen["loaded_from"]
    assert seen["matplotlib"] == "hidden"
    assert seen["bake"] == 0 and {"temperature.exr", "report.html", "twin.glb", "inspection.ifc",
                                  "thermal_twin.blend"} <= set(seen["bake_files"])
    assert seen["projection_bake"] == 0 and seen["projection_kernels"] == "numba 0.60.0"
    assert seen["numba_from"].startswith(str(site))
    assert seen["report"] == 0 and seen["report_images"] >= 2  # preview and charts, drawn without matplotlib
    assert seen["export_ifc"] == 0 and seen["ifc_proxies"] >= 2 and seen["ifcopenshell_from"].startswith(str(site))
    assert seen["dji_raw_shape"] == [512, 640]
    # degrees C from the bundled dji-thermal-cli, the same numbers as the venv's copy gives
    from dji_thermal_cli import api

    venv = np.asarray(api.measure(dji, unit="C").temperature, np.float64)
    assert seen["dji_celsius"]["from"].startswith(str(site)), seen["dji_celsius"]
    assert seen["dji_celsius"]["shape"] == [512, 640]
    assert seen["dji_celsius"]["median"] == pytest.approx(float(np.median(venv)), abs=1e-4)
    assert seen["dji_celsius"]["max"] == pytest.approx(float(venv.max()), abs=1e-4)
    # point twins from the zip: PLY out of the COLMAP points, LAZ in and out (lazrs' own wheel)
    assert seen["point_bake"] == 0 and {"temperature_c", "views", "std_c"} <= set(seen["point_fields"])
    assert seen["laz_bake"] == 0 and {"temperature_c", "views", "std_c"} <= set(seen["laz_fields"])
    assert seen["e57_bake"] == 0
    assert seen["georeference"] == 0 and seen["pyproj_from"].startswith(str(site))
    assert seen["laz_agree"] > 0.98 and all(p.startswith(str(site)) for p in seen["point_libraries"])
    # a georeferenced bake and its orthomosaic: a COG through the zip's rasterio (GDAL inside), from the
    # command line and from the Blender operator on the saved, placed .blend
    assert seen["geo_bake"] == 0 and seen["ortho"] == 0 and seen["rasterio_from"].startswith(str(site))
    assert seen["ortho_crs"] == 32633 and seen["ortho_layout"] == "COG" and seen["ortho_seen"] > 0.2
    assert seen["ortho_operator"] == ["FINISHED"]
    # active thermography from the zip: the plate's four positions mapped into HDF5 (the zip's h5py),
    # its four defects found, and the sequence twin scrubbed in Blender
    assert seen["sequence"] == 0 and seen["h5py_from"].startswith(str(site))
    assert seen["stack_shape"][0] == 300 and seen["sequence_defects"] == 4
    assert seen["sequence_twin"] == ["FINISHED"] and "frame 50" in seen["sequence_shown"]
