"""Thermal image files -> float32 arrays in the survey's units (raw counts or degrees C), exactly.

16-bit PNG/TIFF keep their integer counts (23456 reads as 23456.0, not 0.3579), float TIFF/EXR
and NPY keep their values; NaN marks no-data. Rows are top-down as in the file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..base.errors import InputError
from ..base.packages import missing_package

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # must precede the first `import cv2`

EXTENSIONS = {
    ".png": "png", ".tif": "tiff", ".tiff": "tiff", ".exr": "exr", ".npy": "npy",
    ".jpg": "dji_rjpeg", ".jpeg": "dji_rjpeg",
}


def detect_format(path: Path) -> str:
    fmt = EXTENSIONS.get(path.suffix.lower())
    if fmt is None:
        raise InputError(f"unknown thermal image type {path.suffix!r}", path)
    return fmt


def _read_flir(path: Path) -> np.ndarray:
    """FLIR radiometric JPEG through flyr (optional, EUPL-1.2): degrees C."""
    try:
        import flyr
    except ImportError:
        raise InputError(missing_package("A FLIR radiometric JPEG", "flyr", "flyr", bundled=False,
                                         instead="bake FLIR surveys with the command line where flyr is installed"),
                         path) from None
    try:
        return np.asarray(flyr.unpack(str(path)).celsius, dtype=np.float32)
    except Exception as exc:  # flyr raises many kinds on files it cannot parse
        raise InputError(f"flyr could not read this FLIR JPEG ({exc})", path) from None


def _read_dji_celsius(path: Path) -> np.ndarray:
    """DJI R-JPEG in degrees C through dji-thermal-cli (bundled; a port of DJI's SDK conversion that uses the
    file's own emissivity, distance, humidity and reflected temperature)."""
    try:
        from dji_thermal_cli import api
    except ImportError:
        raise InputError(missing_package(
            "Degrees C from a DJI R-JPEG", "dji-thermal-cli", "--ignore-requires-python dji-thermal-cli pillow",
            bundled=False, why_not="the platform zip leaves it out: its licence, AGPL-3.0, is not one the Blender "
            "Extensions platform lists; the full zip (dist/full/ of make extension) bundles it",
            instead='use values = "raw" and calibrate with probes (Calibration panel)'), path) from None
    try:
        m = api.measure(path, unit="C")
    except Exception as exc:  # the SDK's own error family
        raise InputError(f"dji-thermal-cli could not measure this file ({exc})", path) from None
    t = np.asarray(m.temperature, np.float32)
    t[t <= -273.0] = np.nan  # its no-data is absolute zero
    return t


def read_thermal(path, fmt: str = "auto", nodata: float | None = None, kelvin: bool = False,
                 rjpeg_celsius: bool = False) -> np.ndarray:
    """One thermal image as a float32 (H, W) array; NaN where the sensor gave no data.

    DJI R-JPEGs give raw counts, or degrees C with rjpeg_celsius (through dji-thermal-cli)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("thermal image not found", path)
    fmt = detect_format(path) if fmt == "auto" else fmt
    if fmt == "npy":
        try:
            data = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise InputError(f"not a readable .npy array ({exc})", path) from None
    elif fmt in ("png", "tiff", "exr"):
        import cv2

        data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
        if data is None:
            raise InputError(f"could not decode the image as {fmt} (corrupt or truncated)", path)
    elif fmt == "dji_rjpeg" and rjpeg_celsius:
        data = _read_dji_celsius(path)
    elif fmt == "dji_rjpeg":
        from .rjpeg import read_dji_raw

        data = read_dji_raw(path)
    elif fmt == "flir_rjpeg":
        data = _read_flir(path)
    else:
        raise InputError(f"unknown thermal format {fmt!r}", path)
    if data.ndim == 3:
        if data.shape[2] in (3, 4) and np.array_equal(data[..., 0], data[..., 1]):
            data = data[..., 0]  # grey stored as RGB(A)
        else:
            raise InputError(f"expected a single-channel thermal image, got shape {data.shape}", path)
    if data.ndim != 2:
        raise InputError(f"expected a 2D thermal image, got shape {data.shape}", path)
    if data.dtype == np.uint8:
        raise InputError("8-bit images carry no radiometric data; use 16-bit counts or float values", path)
    out = data.astype(np.float32)
    if nodata is not None:
        out[out == np.float32(nodata)] = np.nan
    if kelvin:
        out = out - np.float32(273.15)
    return out
