"""Decoded thermal frames kept across output folders: each file is decoded once.

DJI's conversion to degrees C (dji-thermal-cli) takes 2.5 to 4 s a frame on a busy machine, and
every bake, validate or sequence into a new --out folder used to pay it again for every frame
(issue #34). Frames whose decoding is costly (DJI R-JPEG in degrees C, FLIR JPEG) are stored as
.npy under a key of the file's bytes and everything the decoding depends on (format, units,
no-data, the decoder's version), so an edited or replaced image is decoded afresh and a stale
entry can never be read. The folder is `.thermal_frames` beside the survey, or the user's cache
folder when that one cannot be written (a survey on a read-only share);
THERMAL_TWIN_FRAME_CACHE names another. An entry that does not load (truncated, damaged) is
decoded again and replaced. The 16-bit and float formats are read directly: reading them is as
fast as hashing them.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .thermal_images import detect_format, read_thermal
from .view_cache import file_digest

FOLDER = ".thermal_frames"
ENV = "THERMAL_TWIN_FRAME_CACHE"
FORMAT = 1  # bump when what an entry holds changes


def _decoder_version(fmt: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    name = "dji-thermal-cli" if fmt == "dji_rjpeg" else "flyr"
    try:
        return f"{name} {version(name)}"
    except PackageNotFoundError:
        return f"{name} (not installed)"


def costly(fmt: str, rjpeg_celsius: bool) -> bool:
    """Whether decoding a frame of this format is worth a cache entry."""
    return (fmt == "dji_rjpeg" and rjpeg_celsius) or fmt == "flir_rjpeg"


def user_cache_folder() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or (
        os.environ.get("LOCALAPPDATA") if os.name == "nt" else None) or Path.home() / ".cache"
    return Path(base) / "thermal_twin" / "frames"


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe."):
            pass
        return True
    except OSError:
        return False


def cache_folder(survey_root: Path) -> Path | None:
    """Where the frames go: THERMAL_TWIN_FRAME_CACHE, else beside the survey, else the user's
    cache folder; None when none of them can be written (then nothing is cached)."""
    chosen = os.environ.get(ENV)
    candidates = [Path(chosen)] if chosen else [Path(survey_root) / FOLDER, user_cache_folder()]
    return next((c for c in candidates if _writable(c)), None)


class FrameCache:
    """read() decodes a frame as thermal_images.read_thermal does, through the cache."""

    def __init__(self, folder: Path | None, survey_root: Path | None = None):
        """folder: where the entries go (None: no cache), or found from survey_root when a
        frame first needs one (a survey of TIFF counts makes no folder at all)."""
        self._folder, self._root = folder, survey_root
        self.hits = self.decoded = 0

    @classmethod
    def for_survey(cls, survey, enabled: bool = True) -> FrameCache:
        return cls(None, survey.root if enabled else None)

    @property
    def folder(self) -> Path | None:
        if self._folder is None and self._root is not None:
            self._folder, self._root = cache_folder(self._root), None
        return self._folder

    def key(self, path: Path, fmt: str, nodata, kelvin: bool, rjpeg_celsius: bool) -> str:
        parts = [FORMAT, file_digest(path), fmt, nodata, kelvin, rjpeg_celsius, _decoder_version(fmt)]
        return hashlib.sha256(json.dumps(parts, default=str).encode()).hexdigest()[:40]

    def read(self, path, fmt: str = "auto", nodata: float | None = None, kelvin: bool = False,
             rjpeg_celsius: bool = False) -> np.ndarray:
        path = Path(path)
        real_fmt = detect_format(path) if fmt == "auto" and path.is_file() else fmt
        if not path.is_file() or not costly(real_fmt, rjpeg_celsius) or self.folder is None:
            return read_thermal(path, fmt, nodata, kelvin=kelvin, rjpeg_celsius=rjpeg_celsius)
        entry = self.folder / f"{self.key(path, real_fmt, nodata, kelvin, rjpeg_celsius)}.npy"
        if entry.is_file():
            try:
                values = np.load(entry, allow_pickle=False)
                if values.dtype == np.float32 and values.ndim == 2:
                    self.hits += 1
                    return values
            except (OSError, ValueError, EOFError):
                pass  # damaged or truncated: decoded again below, and replaced
        values = read_thermal(path, fmt, nodata, kelvin=kelvin, rjpeg_celsius=rjpeg_celsius)
        self.decoded += 1
        tmp = None
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=f".{entry.stem}.", suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                np.save(fh, values, allow_pickle=False)
            os.replace(tmp, entry)  # atomic: a reader sees the whole entry or none
        except OSError:  # a full disk costs the next run a decode, never this one its frame
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
        return values
