"""Pose hints from a thermal JPEG's metadata: capture time, GPS position, gimbal and flight angles.

EXIF (DateTimeOriginal, the GPS IFD) is read from the APP1 TIFF structure, DJI's XMP
(drone-dji:GimbalYawDegree, AbsoluteAltitude, ...) from the XMP packet: our own small parsers,
no image library. Hints are what the file says; fields it does not carry are None.
"""

from __future__ import annotations

import re
import struct
from dataclasses import asdict, dataclass
from pathlib import Path

from ..base.errors import InputError

_XMP_KEYS = {"GimbalYawDegree": "gimbal_yaw_deg", "GimbalPitchDegree": "gimbal_pitch_deg",
             "GimbalRollDegree": "gimbal_roll_deg", "FlightYawDegree": "flight_yaw_deg",
             "FlightPitchDegree": "flight_pitch_deg", "FlightRollDegree": "flight_roll_deg",
             "AbsoluteAltitude": "absolute_altitude_m", "RelativeAltitude": "relative_altitude_m"}
# TIFF field types (TIFF 6.0 and the EXIF additions): byte size and struct code of one value;
# 2 ASCII, 5 RATIONAL and 10 SRATIONAL are decoded apart. Entries of any other type are skipped,
# as the TIFF specification asks of readers.
_TYPES = {1: (1, "B"), 2: (1, None), 3: (2, "H"), 4: (4, "I"), 5: (8, None), 6: (1, "b"), 7: (1, "B"),
          8: (2, "h"), 9: (4, "i"), 10: (8, None), 11: (4, "f"), 12: (8, "d"), 13: (4, "I")}


@dataclass
class PoseHints:
    captured_at: str | None = None  # EXIF DateTimeOriginal, "YYYY:MM:DD HH:MM:SS" (camera local time)
    camera_make: str | None = None  # EXIF Make / Model
    camera_model: str | None = None
    latitude_deg: float | None = None
    longitude_deg: float | None = None
    gps_altitude_m: float | None = None
    absolute_altitude_m: float | None = None
    relative_altitude_m: float | None = None
    gimbal_yaw_deg: float | None = None
    gimbal_pitch_deg: float | None = None
    gimbal_roll_deg: float | None = None
    flight_yaw_deg: float | None = None
    flight_pitch_deg: float | None = None
    flight_roll_deg: float | None = None

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}


def read_pose_hints(path) -> PoseHints:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot be read: {exc}", path) from None
    if data[:2] != b"\xff\xd8":
        raise InputError("not a JPEG file (no SOI marker)", path)
    hints = PoseHints()
    tiff = _exif_tiff(data, path)
    if tiff is not None:
        _read_exif(tiff, hints, path)
    _read_xmp(data, hints)
    return hints


def views_metadata(views) -> dict:
    """Capture time, GPS and gimbal angles of every JPEG thermal view (what its EXIF/XMP says)."""
    out = {}
    for view in views:
        if view.image_path.suffix.lower() in (".jpg", ".jpeg"):
            try:
                out[view.name] = read_pose_hints(view.image_path).to_dict()
            except InputError as exc:
                out[view.name] = {"error": str(exc)}
    return out


def _exif_tiff(data: bytes, path) -> bytes | None:
    """The TIFF block of the APP1 "Exif" segment, or None."""
    pos = 2
    while pos + 4 <= len(data) and data[pos] == 0xFF:
        marker = data[pos + 1]
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no metadata beyond
            return None
        length = struct.unpack(">H", data[pos + 2:pos + 4])[0]
        if length < 2 or pos + 2 + length > len(data):
            raise InputError(f"JPEG segment 0x{marker:02X} at byte {pos} runs past the end of the file", path)
        if marker == 0xE1 and data[pos + 4:pos + 10] == b"Exif\x00\x00":
            return data[pos + 10:pos + 2 + length]
        pos += 2 + length
    return None


def _ifd(tiff: bytes, offset: int, endian: str, path) -> dict:
    """{tag: (type, count, value bytes)} of one IFD."""
    if offset + 2 > len(tiff):
        raise InputError(f"EXIF directory at {offset} lies outside the EXIF block", path)
    (n,) = struct.unpack(endian + "H", tiff[offset:offset + 2])
    entries = {}
    for k in range(n):
        e = offset + 2 + 12 * k
        if e + 12 > len(tiff):
            raise InputError("EXIF directory is truncated", path)
        tag, typ, count = struct.unpack(endian + "HHI", tiff[e:e + 8])
        if typ not in _TYPES:
            continue
        size = _TYPES[typ][0] * count
        if size <= 4:
            raw = tiff[e + 8:e + 8 + size]
        else:
            (at,) = struct.unpack(endian + "I", tiff[e + 8:e + 12])
            if at + size > len(tiff):
                raise InputError(f"EXIF tag 0x{tag:04X} points outside the EXIF block", path)
            raw = tiff[at:at + size]
        entries[tag] = (typ, count, raw)
    return entries


def _values(entry, endian):
    typ, count, raw = entry
    if typ == 2:
        return raw.split(b"\x00")[0].decode("ascii", "replace")
    if typ in (5, 10):
        nums = struct.unpack(endian + ("I" if typ == 5 else "i") * (2 * count), raw)
        return [a / b if b else float("nan") for a, b in zip(nums[::2], nums[1::2])]
    return list(struct.unpack(endian + _TYPES[typ][1] * count, raw))


def _read_exif(tiff: bytes, hints: PoseHints, path):
    if tiff[:2] not in (b"II", b"MM"):
        raise InputError("EXIF block is not a TIFF structure", path)
    endian = "<" if tiff[:2] == b"II" else ">"
    (ifd0_at,) = struct.unpack(endian + "I", tiff[4:8])
    ifd0 = _ifd(tiff, ifd0_at, endian, path)
    for tag, name in ((0x010F, "camera_make"), (0x0110, "camera_model")):
        if tag in ifd0 and ifd0[tag][0] == 2:
            setattr(hints, name, _values(ifd0[tag], endian).strip() or None)
    if 0x8769 in ifd0:
        exif = _ifd(tiff, _values(ifd0[0x8769], endian)[0], endian, path)
        if 0x9003 in exif:
            hints.captured_at = _values(exif[0x9003], endian).strip() or None
    if 0x8825 in ifd0:
        gps = _ifd(tiff, _values(ifd0[0x8825], endian)[0], endian, path)
        for ref_tag, tag, name, negative in ((1, 2, "latitude_deg", "S"), (3, 4, "longitude_deg", "W")):
            if tag in gps:
                d, m, s = (_values(gps[tag], endian) + [0.0, 0.0, 0.0])[:3]
                value = d + m / 60 + s / 3600
                if ref_tag in gps and _values(gps[ref_tag], endian).upper().startswith(negative):
                    value = -value
                setattr(hints, name, value)
        if 6 in gps:
            alt = _values(gps[6], endian)[0]
            below = 5 in gps and _values(gps[5], endian)[0] == 1
            hints.gps_altitude_m = -alt if below else alt


def _read_xmp(data: bytes, hints: PoseHints):
    start = data.find(b"<x:xmpmeta")
    end = data.find(b"</x:xmpmeta>", start)
    if start < 0 or end < 0:
        return
    xmp = data[start:end].decode("utf-8", "replace")
    for key, name in _XMP_KEYS.items():
        m = re.search(rf'drone-dji:{key}="([^"]*)"', xmp) or re.search(rf"<drone-dji:{key}>([^<]*)<", xmp)
        if m:
            try:
                setattr(hints, name, float(m.group(1)))
            except ValueError:
                pass
