"""False colour: the perceptually uniform maps (inferno by default) as 256-entry tables, looked up
the way matplotlib does (a value picks one of 256 bins; below the range the first colour, above
it the last), so the legend, preview.png, the GLB, the report and Blender's review material
(which samples the same table as an image, nearest texel) show the very same colours."""

from __future__ import annotations

import numpy as np

from .colormap_data import TABLES

NAMES = tuple(TABLES)
DEFAULT = "inferno"
NO_DATA_GREY = 0.5  # NaN (no view saw the texel) is mid grey
SIZE = 256


def table(name: str = DEFAULT) -> np.ndarray:
    """(256, 3) sRGB values in [0, 1]."""
    if name not in TABLES:
        raise ValueError(f"unknown colour map {name!r} (one of {', '.join(NAMES)})")
    return np.asarray(TABLES[name], np.float64)


def bins(values: np.ndarray, vmin: float, vmax: float) -> np.ndarray:
    """The table index of each value (matplotlib's Normalize + Colormap: floor(t * 256), clipped)."""
    t = (np.asarray(values, np.float64) - vmin) / max(vmax - vmin, 1e-12)
    return np.clip(np.floor(np.nan_to_num(t, nan=0.0) * SIZE), 0, SIZE - 1).astype(np.int64)


def false_colour(values: np.ndarray, vmin: float, vmax: float, name: str = DEFAULT) -> np.ndarray:
    """sRGB in [0, 1], shape values.shape + (3,); NaN becomes mid grey."""
    values = np.asarray(values)
    rgb = table(name)[bins(values, vmin, vmax)]
    rgb[np.isnan(values)] = NO_DATA_GREY
    return rgb


def false_colour_bytes(values: np.ndarray, vmin: float, vmax: float, name: str = DEFAULT,
                       bgr: bool = False) -> np.ndarray:
    """false_colour as 8-bit sRGB, shape values.shape + (3,), RGB order (BGR, OpenCV's, with bgr):
    each colour's byte is floor(255 c + 0.5), as Blender turns a float pixel into a byte one, and
    NaN is 128. A lookup in a byte table: the float colours of a 2048^2 texture are 100 MB, and
    turning them into bytes another pass over them."""
    values = np.asarray(values)
    lut = np.floor(np.vstack([table(name), [NO_DATA_GREY] * 3]) * 255 + 0.5).astype(np.uint8)
    index = bins(values, vmin, vmax)
    index[np.isnan(values)] = SIZE  # the grey row after the table's
    return lut[:, ::-1][index] if bgr else lut[index]


def srgb_to_linear(c):
    """IEC 61966-2-1 decoding: display sRGB -> scene-linear (what Blender's shaders work in)."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    """IEC 61966-2-1 encoding, the inverse of srgb_to_linear (Blender's 'Standard' view transform)."""
    c = np.clip(np.asarray(c, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
