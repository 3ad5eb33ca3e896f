"""Thermal image formats: exact values, no-data, DJI R-JPEG raw counts, clear errors."""

import re

import cv2
import numpy as np
import pytest
from conftest import dataset

from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.io.rjpeg import read_dji_raw
from thermal_twin.thermal_addon.io.thermal_images import read_thermal

SAMPLES = ("radiometric_samples",)
DJI_APP3 = ["DJI_H20T.jpg", "H20T_DJI_0001_R.JPG", "M2EA_DJI_0001_R.JPG", "M30T_DJI_0001_R.JPG",
            "M3TD_DJI_0001_R.JPG", "M3T_DJI_0001_R.JPG", "M4T_DJI_0001_R.JPG"]
NOT_DJI_APP3 = ["DJI_XTS.jpg", "FLIR.jpg", "FLIR_AX8.jpg", "FLIR_E40.jpg", "FLIR_T640.jpg"]


def exiftool_fields(name):
    raw = dataset(*SAMPLES, name.rsplit(".", 1)[0] + ".exiftool.txt").read_bytes()
    text = raw.decode("utf-16") if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else raw.decode("utf-8", "replace")
    fields = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep:
            fields.setdefault(key.strip(), value.strip())
    return fields


@pytest.mark.parametrize("name", DJI_APP3)
def test_dji_raw_counts_match_the_exiftool_dump(name):
    counts = read_dji_raw(dataset(*SAMPLES, name))
    fields = exiftool_fields(name)
    h, w = counts.shape
    nbytes = re.search(r"(\d+) bytes", fields.get("Thermal Data", ""))
    if nbytes:  # the dump gives the raw block's size
        assert w * h * 2 == int(nbytes.group(1))
    width, height = int(fields["Image Width"]), int(fields["Image Height"])
    assert (w, h) in ((width, height), (width // 2, height // 2))
    assert counts.dtype == np.uint16 and 1000 < np.median(counts) < 40000 and counts.min() > 0
    # a scene has structure: counts are not constant
    assert counts.std() > 5


@pytest.mark.parametrize("name", NOT_DJI_APP3)
def test_other_radiometric_jpegs_give_a_clear_error(name):
    with pytest.raises(InputError) as err:
        read_dji_raw(dataset(*SAMPLES, name))
    assert name in str(err.value)


def test_the_real_survey_images_read_as_raw(tmp_path):
    images = sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))
    assert len(images) == 33
    counts = read_thermal(images[0], "dji_rjpeg")
    assert counts.shape == (512, 640) and counts.dtype == np.float32


def test_truncated_and_garbled_rjpeg(tmp_path):
    data = dataset(*SAMPLES, "M2EA_DJI_0001_R.JPG").read_bytes()
    short = tmp_path / "short.JPG"
    short.write_bytes(data[:200000])
    with pytest.raises(InputError, match="short.JPG"):
        read_dji_raw(short)
    garbled = bytearray(data)
    start = garbled.index(b"\xff\xe3")
    garbled[start + 2:start + 4] = b"\xff\xff"  # an APP3 length that runs past the next marker
    bad = tmp_path / "garbled.JPG"
    bad.write_bytes(bytes(garbled))
    with pytest.raises(InputError, match="garbled.JPG"):
        read_dji_raw(bad)
    notjpeg = tmp_path / "x.jpg"
    notjpeg.write_bytes(b"hello")
    with pytest.raises(InputError, match="not a JPEG"):
        read_dji_raw(notjpeg)


def test_16bit_counts_are_exact_and_nodata_is_nan(tmp_path):
    counts = np.array([[23456, 0], [65535, 1]], np.uint16)
    cv2.imwrite(str(tmp_path / "a.png"), counts)
    cv2.imwrite(str(tmp_path / "a.tif"), counts)
    np.save(tmp_path / "a.npy", counts.astype(np.float32))
    for name in ("a.png", "a.tif", "a.npy"):
        values = read_thermal(tmp_path / name, nodata=0)
        assert values[0, 0] == 23456.0 and values[1, 0] == 65535.0 and np.isnan(values[0, 1]), name
    assert read_thermal(tmp_path / "a.png", nodata=None, kelvin=True)[1, 1] == pytest.approx(1 - 273.15)
    cv2.imwrite(str(tmp_path / "eight.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(InputError, match="8-bit"):
        read_thermal(tmp_path / "eight.png")
    (tmp_path / "broken.png").write_bytes(b"\x89PNG broken")
    with pytest.raises(InputError, match="broken.png"):
        read_thermal(tmp_path / "broken.png")


def test_blender_image_holds_exact_counts(blender):
    """A 16-bit count of 23456 reads back from the projector image as 23456.0, not 0.3579."""
    from thermal_twin.thermal_addon.scene.projectors import thermal_image

    values = np.array([[23456.0, np.nan], [65535.0, 7.25]], np.float32)
    image = thermal_image("t", values, np.ones_like(values))
    px = np.empty(16, np.float32)
    image.pixels.foreach_get(px)
    rgba = px.reshape(2, 2, 4)[::-1]  # back to top-down rows
    assert rgba[0, 0, 0] == 23456.0 and rgba[1, 0, 0] == 65535.0 and rgba[1, 1, 0] == 7.25
    assert rgba[0, 1, 2] == 0.0 and rgba[0, 0, 2] == 1.0  # no-data pixel: B = 0
    assert image.colorspace_settings.name == "Non-Color" and image.is_float


@pytest.mark.parametrize("name", sorted(p.name for p in dataset(*SAMPLES).iterdir()
                                        if p.suffix.lower() == ".jpg"))
def test_capture_time_matches_pillow(name):
    """(The ExifTool dumps beside the samples were made from earlier copies of some files: their
    dates and GPS disagree with the files, so Pillow's EXIF reader is the reference here.)"""
    from PIL import Image

    from thermal_twin.thermal_addon.io.pose_hints import read_pose_hints

    with Image.open(dataset(*SAMPLES, name)) as im:
        expected = im.getexif().get_ifd(0x8769).get(0x9003)
    assert expected, name
    assert read_pose_hints(dataset(*SAMPLES, name)).captured_at == expected.strip()


def _pillow_hints(path):
    """GPS from Pillow's EXIF reader and the drone-dji attributes from its raw XMP through ElementTree."""
    import xml.etree.ElementTree as ET

    from PIL import Image

    with Image.open(path) as im:
        gps = im.getexif().get_ifd(0x8825)
        xmp = im.info.get("xmp")
    out = {}
    if gps:
        dms = lambda v: float(v[0]) + float(v[1]) / 60 + float(v[2]) / 3600  # noqa: E731
        out["latitude_deg"] = dms(gps[2]) * (-1 if gps[1] == "S" else 1)
        out["longitude_deg"] = dms(gps[4]) * (-1 if gps[3] == "W" else 1)
    if xmp:
        for el in ET.fromstring(xmp).iter():
            for key, value in el.attrib.items():
                if key.endswith("}GimbalYawDegree"):
                    out["gimbal_yaw_deg"] = float(value)
                if key.endswith("}RelativeAltitude"):
                    out["relative_altitude_m"] = float(value)
    return out


def test_gps_and_gimbal_hints_of_the_real_survey_match_pillow():
    from thermal_twin.thermal_addon.io.pose_hints import read_pose_hints

    images = sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))
    assert len(images) >= 30
    for path in images + [dataset(*SAMPLES, "DJI_H20T.jpg")]:
        ours = read_pose_hints(path).to_dict()
        theirs = _pillow_hints(path)
        assert {"latitude_deg", "longitude_deg", "gimbal_yaw_deg"} <= set(theirs), path.name
        for key, value in theirs.items():
            assert ours[key] == pytest.approx(value, abs=1e-9), (path.name, key)
        assert -90.5 <= ours["gimbal_pitch_deg"] <= 0


def test_truncated_metadata_is_a_clear_error(tmp_path):
    from thermal_twin.thermal_addon.io.pose_hints import read_pose_hints

    data = dataset("dji_m2ea_nadir", "images").glob("*_T.JPG").__next__().read_bytes()
    cut = tmp_path / "cut.jpg"
    cut.write_bytes(data[:300])  # inside the EXIF segment
    with pytest.raises(InputError, match="cut.jpg"):
        read_pose_hints(cut)
    (tmp_path / "x.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(InputError, match="not a JPEG"):
        read_pose_hints(tmp_path / "x.jpg")


def _tiff_ifd(entries, start):
    """One little-endian IFD at byte `start` of the TIFF block, values over 4 bytes after it."""
    import struct

    head = struct.pack("<H", len(entries))
    body, data = b"", b""
    data_at = start + 2 + 12 * len(entries) + 4
    for tag, typ, count, payload in sorted(entries):
        if len(payload) <= 4:
            body += struct.pack("<HHI", tag, typ, count) + payload.ljust(4, b"\0")
        else:
            body += struct.pack("<HHII", tag, typ, count, data_at + len(data))
            data += payload + b"\0" * (len(payload) % 2)
    return head + body + struct.pack("<I", 0) + data


def _exif_with_every_tiff_type():
    """EXIF (TIFF) bytes whose IFD0 holds entries of the types 6, 8, 11, 12, 13 and an unknown
    type 99, with the Exif pointer itself of type IFD (13), as cameras and editing tools write them."""
    import struct

    def rational(*values):
        return b"".join(struct.pack("<II", round(v * 1000), 1000) for v in values)

    exif_entries = [(0x9003, 2, 20, b"2026:12:16 10:20:30\0")]
    gps_entries = [(1, 2, 2, b"S\0"), (2, 5, 3, rational(33, 51, 7.25)), (3, 2, 2, b"W\0"),
                   (4, 5, 3, rational(151, 12, 40.5)), (5, 1, 1, b"\1"), (6, 5, 1, rational(12.5))]

    def ifd0(exif_at, gps_at, sub_at):
        return [(0x010F, 2, 4, b"DJI\0"), (0xA001, 8, 2, struct.pack("<hh", -3, 7)),
                (0xA002, 11, 1, struct.pack("<f", 1.5)), (0xA003, 12, 2, struct.pack("<dd", 2.25, -1e-3)),
                (0xA004, 6, 2, struct.pack("<bb", -1, 2)), (0xA005, 13, 1, struct.pack("<I", sub_at)),
                (0xA006, 99, 3, b"\1\2\3"), (0x8769, 13, 1, struct.pack("<I", exif_at)),
                (0x8825, 4, 1, struct.pack("<I", gps_at))]

    size0 = len(_tiff_ifd(ifd0(0, 0, 0), 8))
    exif_at = 8 + size0
    exif = _tiff_ifd(exif_entries, exif_at)
    gps_at = exif_at + len(exif)
    gps = _tiff_ifd(gps_entries, gps_at)
    sub_at = gps_at + len(gps)
    sub = _tiff_ifd([(0x0001, 3, 1, struct.pack("<H", 5))], sub_at)
    return b"II*\0" + struct.pack("<I", 8) + _tiff_ifd(ifd0(exif_at, gps_at, sub_at), 8) + exif + gps + sub


def test_every_tiff_field_type_reads_and_matches_pillow(tmp_path):
    """SSHORT, FLOAT, DOUBLE, SBYTE and IFD entries (and one of an unknown type) are read or
    skipped, not a KeyError; the hints agree with Pillow's reading of the same EXIF bytes."""
    from PIL import Image

    from thermal_twin.thermal_addon.io.pose_hints import read_pose_hints

    tiff = _exif_with_every_tiff_type()
    app1 = b"Exif\0\0" + tiff
    jpeg = tmp_path / "types.jpg"
    jpeg.write_bytes(b"\xff\xd8\xff\xe1" + (len(app1) + 2).to_bytes(2, "big") + app1 + b"\xff\xd9")
    ours = read_pose_hints(jpeg)
    exif = Image.Exif()
    exif.load(app1)
    gps = exif.get_ifd(0x8825)
    dms = lambda v: float(v[0]) + float(v[1]) / 60 + float(v[2]) / 3600  # noqa: E731
    assert ours.captured_at == exif.get_ifd(0x8769)[0x9003] == "2026:12:16 10:20:30"
    assert ours.latitude_deg == pytest.approx(-dms(gps[2]), abs=1e-12)
    assert ours.longitude_deg == pytest.approx(-dms(gps[4]), abs=1e-12)
    assert ours.gps_altitude_m == pytest.approx(-float(gps[6]), abs=1e-12)
    assert exif[0xA002] == pytest.approx(1.5) and exif[0xA003] == (2.25, -1e-3)  # Pillow read them too
