"""Decoded frames kept across output folders (frame_cache.py): DJI's conversion to degrees C runs
once per file, counted at the decoder itself."""

import json
import shutil

import numpy as np
import pytest
from conftest import dataset, real_survey

from thermal_twin.thermal_addon.io import thermal_images
from thermal_twin.thermal_addon.io.frame_cache import ENV, FrameCache


@pytest.fixture
def decodes(monkeypatch):
    """Every call of DJI's conversion (the real one), counted by file name."""
    calls = []
    real = thermal_images._read_dji_celsius

    def counted(path):
        calls.append(path.name)
        return real(path)

    monkeypatch.setattr(thermal_images, "_read_dji_celsius", counted)
    return calls


def _files(n, start=0):
    return sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[start:start + n]


def test_a_frame_is_decoded_once_and_again_only_when_its_bytes_change(tmp_path, decodes):
    first, second = _files(2)
    image = tmp_path / "frame.JPG"
    shutil.copy(first, image)
    cache = FrameCache(tmp_path / "frames")
    a = cache.read(image, "dji_rjpeg", rjpeg_celsius=True)
    b = cache.read(image, "dji_rjpeg", rjpeg_celsius=True)
    assert decodes == ["frame.JPG"] and b.dtype == np.float32
    np.testing.assert_array_equal(a, b)  # the very floats: NaN where DJI gives none, in the same places
    np.testing.assert_array_equal(a, thermal_images.read_thermal(first, "dji_rjpeg", rjpeg_celsius=True))
    # the raw counts are not what is cached (read directly: as fast as hashing the file)
    cache.read(image, "dji_rjpeg")
    assert len(decodes) == 2 and len(list((tmp_path / "frames").glob("*.npy"))) == 1
    # another image under the same name: decoded afresh, never the stale entry
    shutil.copy(second, image)
    c = cache.read(image, "dji_rjpeg", rjpeg_celsius=True)
    assert len(decodes) == 3 and not np.array_equal(np.nan_to_num(c), np.nan_to_num(a))
    # a damaged entry is decoded again and replaced
    for entry in (tmp_path / "frames").glob("*.npy"):
        entry.write_bytes(entry.read_bytes()[:100])
    np.testing.assert_array_equal(cache.read(image, "dji_rjpeg", rjpeg_celsius=True), c)
    assert len(decodes) == 4
    assert cache.read(image, "dji_rjpeg", rjpeg_celsius=True) is not None and len(decodes) == 4
    # no folder (--no-cache): every read decodes
    FrameCache(None).read(image, "dji_rjpeg", rjpeg_celsius=True)
    assert len(decodes) == 5


@pytest.mark.blender
def test_a_second_validate_into_a_new_folder_decodes_nothing(tmp_path, decodes, monkeypatch):
    from thermal_twin.thermal_addon.app.cli import main

    monkeypatch.delenv(ENV, raising=False)  # beside the survey, as a user gets it
    images = tmp_path / "images"
    images.mkdir()
    files = _files(4, start=10)
    for f in files:
        (images / f.name).symlink_to(f)
    survey = real_survey(tmp_path, 'resolution = 256\nfusion = "median"\nengine = "projection"', images="images")
    figures = []
    for run, flags in (("a", []), ("b", []), ("c", ["--no-cache"])):
        before = len(decodes)
        assert main(["validate", str(survey), "--out", str(tmp_path / run), "--views", files[1].stem, *flags]) == 0
        figures.append(json.loads((tmp_path / run / "validation.json").read_text())["pooled"]["predicted"])
        decodes.append(f"-- {run}: {len(decodes) - before}")
    counts = [int(d.split(": ")[1]) for d in decodes if d.startswith("--")]
    # the first run decodes the 4 frames once (the held-out view's own values come from the cache
    # too), the second none; --no-cache decodes each again, the held-out view twice
    assert counts == [4, 0, 5], decodes
    assert len(list((tmp_path / ".thermal_frames").glob("*.npy"))) == 4
    assert figures[0] == figures[1] == figures[2]
