"""Thermographic sequences: the frames of one camera position, read as a stream.

A sequence's frames are a folder of single-frame images (any thermal image format, in name
order), a multi-page TIFF, or an NPY stack (frames x height x width, memory-mapped). Frames
come out in chunks, so that 1,000 frames never sit in memory at once. Times are the frame rate's
(frame k at k / rate) or a CSV of one timestamp per frame; times are seconds since the flash
(or the heating's start) once `flash_time_s` is subtracted.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .thermal_images import EXTENSIONS, read_thermal

FRAME_CHUNK = 64  # frames per chunk of the stream


@dataclass(frozen=True)
class SequenceSpec:
    """One [[sequence]] entry of the survey."""

    name: str
    frames: Path  # folder, multi-page TIFF or NPY stack
    image: str | None = None  # the COLMAP image whose pose (and camera) the position has
    pose: tuple | None = None  # or an explicit cam_from_world: qw, qx, qy, qz, tx, ty, tz
    frame_rate_hz: float | None = None
    timestamps: Path | None = None  # CSV: one time in seconds per frame (a header row is allowed)
    flash_time_s: float = 0.0
    cold_frame: Path | None = None  # an image of the part before heating; else the frames before the flash


class FrameSource:
    """The frames of a sequence: count, size, and chunks of frames (float32, NaN no-data)."""

    def __init__(self, spec: SequenceSpec, nodata: float | None = None, kelvin: bool = False):
        self.spec, self.nodata, self.kelvin = spec, nodata, kelvin
        path = spec.frames
        self._stack = None
        self._files = None
        self._pages = None
        if path.is_dir():
            self._files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in EXTENSIONS
                                 and not p.name.startswith("."))
            if not self._files:
                raise InputError("no frames in this folder (thermal image files: EXR, TIFF, PNG16, NPY)", path)
            first = read_thermal(self._files[0], nodata=nodata, kelvin=kelvin)
            self.count, self.shape = len(self._files), first.shape
        elif path.suffix.lower() == ".npy":
            try:
                self._stack = np.load(path, mmap_mode="r", allow_pickle=False)
            except (ValueError, OSError) as exc:
                raise InputError(f"not a readable .npy frame stack ({exc})", path) from None
            if self._stack.ndim != 3 or self._stack.shape[0] < 1:
                raise InputError(f"an NPY frame stack is frames x height x width, got shape {self._stack.shape}",
                                 path)
            self.count, self.shape = self._stack.shape[0], tuple(self._stack.shape[1:])
        elif path.suffix.lower() in (".tif", ".tiff"):
            self._pages = _tiff_pages(path)
            self.count, self.shape = len(self._pages), self._pages[0].shape
        elif not path.exists():
            raise InputError("sequence frames not found", path)
        else:
            raise InputError("sequence frames are a folder of images, a multi-page TIFF or an NPY stack", path)

    def frame(self, k: int) -> np.ndarray:
        if self._files is not None:
            data = read_thermal(self._files[k], nodata=self.nodata, kelvin=self.kelvin)
            where = self._files[k]
        elif self._pages is not None:
            data, where = self._pages[k].astype(np.float32), self.spec.frames
        else:
            data, where = np.asarray(self._stack[k], np.float32), self.spec.frames
        if data.shape != self.shape:
            raise InputError(f"frame {k} is {data.shape[1]} x {data.shape[0]}, the first is {self.shape[1]} x "
                             f"{self.shape[0]}: a sequence's frames have one size", where)
        if self._files is None:
            if self.nodata is not None:
                data = np.where(data == np.float32(self.nodata), np.float32(np.nan), data)
            if self.kelvin:
                data = data - np.float32(273.15)
        return data

    def chunks(self, size: int = FRAME_CHUNK):
        """(first frame index, frames (n, H, W) float32) in order."""
        for start in range(0, self.count, size):
            stop = min(start + size, self.count)
            yield start, np.stack([self.frame(k) for k in range(start, stop)])

    def times(self) -> np.ndarray:
        """Seconds since the flash of every frame (float64), checked to increase."""
        spec = self.spec
        if spec.timestamps is not None:
            t = _read_timestamps(spec.timestamps)
            if len(t) != self.count:
                raise InputError(f"{len(t)} timestamps for {self.count} frames", spec.timestamps)
            back = np.flatnonzero(np.diff(t) <= 0)
            if back.size:
                k = int(back[0]) + 1
                raise InputError(f"the timestamps go backwards (or repeat) at frame {k}: {t[k - 1]} then {t[k]}",
                                 spec.timestamps)
        elif spec.frame_rate_hz is not None:
            t = np.arange(self.count, dtype=np.float64) / spec.frame_rate_hz
        else:
            raise InputError(f"sequence {spec.name!r} needs frame_rate_hz or timestamps", spec.frames)
        return t - spec.flash_time_s


def _tiff_pages(path: Path) -> list:
    import cv2

    ok, pages = cv2.imreadmulti(str(path), flags=cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
    if not ok or not pages:
        raise InputError("could not read the multi-page TIFF", path)
    first = pages[0].shape
    for k, page in enumerate(pages):
        if page.ndim != 2:
            raise InputError(f"frame {k} is not a single-channel thermal image (shape {page.shape})", path)
        if page.dtype == np.uint8:
            raise InputError("8-bit frames carry no radiometric data", path)
        if page.shape != first:
            raise InputError(f"frame {k} is {page.shape[1]} x {page.shape[0]}, the first is {first[1]} x {first[0]}: "
                             "a sequence's frames have one size", path)
    return pages


def _read_timestamps(path: Path) -> np.ndarray:
    try:
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and r[0].strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the timestamps ({exc})", path) from None
    values = []
    for line, row in enumerate(rows, start=1):
        try:
            values.append(float(row[-1]))
        except ValueError:
            if line == 1:
                continue  # a header
            raise InputError(f"line {line}: a timestamp must be a number of seconds, got {row[-1]!r}", path) from None
    t = np.asarray(values, np.float64)
    if not len(t) or not np.all(np.isfinite(t)):
        raise InputError("the timestamps must be finite numbers of seconds, one per frame", path)
    return t
