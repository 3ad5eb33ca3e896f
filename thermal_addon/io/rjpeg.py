"""DJI radiometric JPEGs (R-JPEG): the raw 16-bit sensor counts in the APP3 segments.

We walk the JPEG markers ourselves (no decoder needed): the APP3 payloads before the scan,
concatenated, are little-endian uint16 counts of the thermal sensor. The raw size is checked
against the JPEG's frame size (some cameras store a 2x upscaled preview, so half of it is
accepted too); anything else is an error that names the file. Counts are raw units: converting
them to degrees C needs DJI's calibration (dji-thermal-cli, see thermal_images) or a probe fit.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..base.errors import InputError


def _segments(data: bytes, path):
    if data[:2] != b"\xff\xd8":
        raise InputError("not a JPEG (no start-of-image marker)", path)
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            raise InputError(f"corrupt JPEG: expected a marker at byte {pos}", path)
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        (length,) = struct.unpack(">H", data[pos + 2:pos + 4])
        end = pos + 2 + length
        if length < 2 or end > len(data):
            raise InputError(f"truncated JPEG: segment 0x{marker:02X} at byte {pos} runs past the end", path)
        yield marker, data[pos + 4:end]
        if marker == 0xDA:  # start of scan: metadata is over
            return
        pos = end
    raise InputError("truncated JPEG: no image data", path)


def frame_size(segments) -> tuple[int, int] | None:
    for marker, payload in segments:
        if marker in (0xC0, 0xC1, 0xC2) and len(payload) >= 5:
            height, width = struct.unpack(">HH", payload[1:5])
            return width, height
    return None


def read_dji_raw(path) -> np.ndarray:
    """Raw thermal counts (H, W) uint16 of a DJI R-JPEG; InputError for anything else."""
    path = Path(path)
    if not path.is_file():
        raise InputError("thermal image not found", path)
    segments = list(_segments(path.read_bytes(), path))
    raw = b"".join(payload for marker, payload in segments if marker == 0xE3)
    if not raw:
        raise InputError("no DJI thermal data (APP3 segments) in this JPEG: not a DJI R-JPEG", path)
    size = frame_size(segments)
    if size is None:
        raise InputError("corrupt JPEG: no frame header", path)
    w, h = size
    for cw, ch in ((w, h), (w // 2, h // 2)):
        if cw * ch * 2 == len(raw):
            return np.frombuffer(raw, dtype="<u2").reshape(ch, cw).copy()
    raise InputError(f"DJI thermal data has {len(raw)} bytes, which fits neither the {w}x{h} frame nor half of "
                     "it (truncated or unknown layout)", path)
