"""Thermographic sequences: the frames of one camera position, read as a stream.

A sequence's frames are a folder of single-frame images (any thermal image format, in name
order), a multi-page TIFF, or an NPY stack (frames x height x width, memory-mapped). Frames
come out in chunks, so that 1,000 frames never sit in memory at once. Times are the frame rate's
(frame k at k / rate) or a CSV of one timestamp per frame; times are seconds since the flash
(or the heating's start) once `flash_time_s` is subtracted.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.errors import InputError
from ..io.thermal_images import EXTENSIONS, read_thermal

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
    modulation_frequency_hz: float | None = None  # lock-in: the heating's modulation frequency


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
            if self._stack.ndim != 3:
                raise InputError(f"an NPY frame stack is frames x height x width, got shape {self._stack.shape}",
                                 path)
            if self._stack.shape[0] < 1:
                raise InputError("the NPY frame stack holds no frames", path)
            kind = self._stack.dtype
            if not (np.issubdtype(kind, np.integer) or np.issubdtype(kind, np.floating)) or kind == np.uint8:
                raise InputError(f"an NPY frame stack holds temperatures or sensor values (integers or floats), "
                                 f"not {kind}" + (" (8-bit frames carry no radiometric data)" if kind == np.uint8
                                                  else ""), path)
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


def position_camera(survey, model, spec):
    """(Camera, cam_from_world Rigid3) of a [[sequence]] position: its explicit pose with
    [thermal.camera], or its COLMAP image's pose (and camera, with pairing = 'colmap')."""
    from ..base.conventions import Rigid3

    if spec.pose is not None:
        if survey.thermal_camera is None:
            raise InputError(f"[[sequence]] {spec.name!r} has an explicit pose: it needs [thermal.camera]", survey.path)
        qw, qx, qy, qz, tx, ty, tz = spec.pose
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not norm > 0 or not math.isfinite(norm):
            raise InputError(f"[[sequence]] {spec.name!r}: pose has a zero quaternion (qw, qx, qy, qz = "
                             f"{qw}, {qx}, {qy}, {qz})", survey.path)
        return survey.thermal_camera, Rigid3.from_quaternion([qw / norm, qx / norm, qy / norm, qz / norm],
                                                              [tx, ty, tz])
    if model is None:
        raise InputError(f"[[sequence]] {spec.name!r}: image {spec.image!r} needs [reconstruction] colmap",
                         survey.path)
    image = model.image_by_name(spec.image)
    if image is None:
        raise InputError(f"[[sequence]] {spec.name!r}: no image {spec.image!r} in the COLMAP model", survey.path)
    if survey.pairing == "colmap":
        return model.cameras[image.camera_id], image.cam_from_world
    if survey.thermal_camera is None:
        raise InputError(f"[[sequence]] {spec.name!r}: pairing is not 'colmap', so it needs [thermal.camera]",
                         survey.path)
    return survey.thermal_camera, survey.thermal_from_rgb @ image.cam_from_world


def sequence_problems(survey, model, processes=None, order=None) -> list[str]:
    """Every problem of the survey's [[sequence]] positions, each naming its file (thermal check):
    frames, timestamps, cold frames, poses and what the processes need of them."""
    from ..io.thermal_images import read_thermal

    processes = list(processes or survey.thermography.get("process", []))
    order = order or survey.thermography.get("tsr_order", 5)
    problems = []
    for spec in survey.sequences:
        where = f"[[sequence]] {spec.name!r}"
        camera = source = times = None
        try:
            if spec.pose is not None or model is not None or survey.colmap is None:  # else: the model's own problem
                camera, _ = position_camera(survey, model, spec)
        except InputError as exc:
            problems.append(str(exc))
        try:
            source = FrameSource(spec, survey.nodata, kelvin=survey.values == "kelvin")
        except InputError as exc:
            problems.append(str(exc))
        if source is not None:
            if camera is not None and source.shape != (camera.height, camera.width):
                problems.append(f"{spec.frames}: frames are {source.shape[1]} x {source.shape[0]}, the thermal camera "
                                f"{camera.width} x {camera.height}")
            try:
                times = source.times()
            except InputError as exc:
                problems.append(str(exc))
        if spec.cold_frame is not None:
            if not spec.cold_frame.is_file():
                problems.append(f"{spec.cold_frame}: {where} cold_frame not found")
            else:
                try:
                    cold = read_thermal(spec.cold_frame, "auto", survey.nodata, kelvin=survey.values == "kelvin")
                    if source is not None and cold.shape != source.shape:
                        problems.append(f"{spec.cold_frame}: the cold frame is {cold.shape[1]} x {cold.shape[0]}, "
                                        f"the frames {source.shape[1]} x {source.shape[0]}")
                except InputError as exc:
                    problems.append(str(exc))
        elif times is not None and not (times < 0).any():
            problems.append(f"{spec.frames}: {where} has no cold_frame and no frame before the flash (flash_time_s = "
                            f"{spec.flash_time_s})")
        if times is None:
            continue
        after = times[times > 0]
        if {"tsr", "contrast"} & set(processes) and len(after) < order + 2:
            problems.append(f"{spec.frames}: {where} has {len(after)} frames after the flash, TSR of order {order} "
                            f"needs {order + 2}")
        if "ppt" in processes and len(after) > 1 and np.ptp(np.diff(after)) > 1e-6 * np.mean(np.diff(after)):
            problems.append(f"{spec.timestamps or spec.frames}: {where}: pulsed phase thermography needs evenly spaced "
                            "frames")
        if "lockin" in processes:
            if spec.modulation_frequency_hz is None:
                problems.append(f"{survey.path}: {where}: lock-in processing needs modulation_frequency_hz")
            elif len(after) and after[-1] < 2.0 / spec.modulation_frequency_hz:
                problems.append(f"{spec.frames}: {where}: lock-in at {spec.modulation_frequency_hz:g} Hz needs two "
                                f"periods of frames ({2.0 / spec.modulation_frequency_hz:g} s), the record has "
                                f"{after[-1]:g} s")
    return problems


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


STACK_FORMAT = "thermal-twin-sequence-3"  # bump when the stored stack's layout or meaning changes
CHUNK_BYTES = 1 << 20  # a stored chunk of frames holds about this much (scrubbing reads one chunk per frame)


class _GuardedFile(io.RawIOBase):
    """A file for h5py's file-object driver that stops writing at the first failed write (a full
    disk) and remembers the error. HDF5's own driver, failing on a full disk, fails again when the
    file is closed and then crashes the process (a segmentation fault as the exception unwinds or at
    exit); with this file HDF5 closes cleanly, and the error is raised by the writer."""

    def __init__(self, path: Path):
        super().__init__()
        self._f = open(path, "w+b")
        self.failed: OSError | None = None

    def readable(self):
        return True

    def writable(self):
        return True

    def seekable(self):
        return True

    def seek(self, offset, whence=0):
        return self._f.seek(offset, whence)

    def tell(self):
        return self._f.tell()

    def readinto(self, buffer):
        return self._f.readinto(buffer)

    def write(self, data):
        if self.failed is None:
            try:
                return self._f.write(data)
            except OSError as exc:
                self.failed = exc
        return len(data)  # discarded: the file is removed once HDF5 has let go of it

    def truncate(self, size=None):
        if self.failed is None:
            try:
                return self._f.truncate(size)
            except OSError as exc:
                self.failed = exc
        return size

    def flush(self):
        if self.failed is None and not self._f.closed:
            try:
                self._f.flush()
                os.fsync(self._f.fileno())
            except OSError as exc:
                self.failed = exc

    def check(self):
        if self.failed is not None:
            raise self.failed

    def close(self):
        self.flush()
        try:
            self._f.close()
        except OSError as exc:
            self.failed = self.failed or exc
        super().close()


def write_stack(path: Path, attrs: dict, frames_shape: tuple, fixed: dict, blocks):
    """An HDF5 stack at `path`, written under a temporary name and renamed when complete (a
    killed run or a full disk leaves no half stack, and the file is closed before its temporary
    is removed). attrs: the file's attributes; fixed: datasets written whole (taps, times, ...);
    blocks: yields (first frame, frames (n, H, W) float32) into the `frames` dataset, and may
    return further datasets (e.g. the per-frame reference) through StopIteration's value."""
    import h5py

    tmp = path.with_name(path.name + ".partial")
    guard = _GuardedFile(tmp)
    try:
        try:
            with h5py.File(guard, "w") as f:
                f.attrs.update({"format": STACK_FORMAT, **attrs})
                for name, value in fixed.items():
                    f[name] = value
                count, h, w = frames_shape
                per_chunk = max(1, min(count, CHUNK_BYTES // max(h * w * 4, 1)))
                dataset = f.create_dataset("frames", frames_shape, np.float32, chunks=(per_chunk, h, w))
                gen = iter(blocks)
                while True:
                    try:
                        start, frames = next(gen)
                    except StopIteration as stop:
                        extra = stop.value or {}
                        break
                    dataset[start:start + len(frames)] = frames
                    guard.check()
                for name, value in extra.items():
                    f[name] = value
            guard.flush()
            guard.check()
        finally:
            guard.close()
        guard.check()
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


class Stack:
    """A stored position: its frames once (in the survey's units) and each texel's pixel taps;
    a texel's values are gathered from the frames on read, as the mapping gathered them.

    Opening a file that is not a complete stack of this format raises InputError naming `label`
    (what the user knows: the sequence), with the file's own path in the message."""

    def __init__(self, path: Path, label=None, chunk_cache: int | None = None):
        import h5py

        self.path = Path(path)
        try:
            self.file = h5py.File(self.path, "r", **({"rdcc_nbytes": chunk_cache} if chunk_cache else {}))
        except OSError as exc:
            raise InputError(f"the stored stack {self.path} cannot be read ({str(exc).split('(')[0].strip()}): "
                             "run thermal sequence again", label or self.path) from None
        f = self.file
        try:
            if f.attrs.get("format") != STACK_FORMAT:
                raise InputError(f"the stored stack {self.path} is of another version "
                                 f"({f.attrs.get('format')}): run thermal sequence again", label or self.path)
            self.times = f["times"][...]
            self.texels = f["texels"][...]
            self.sample = f["sample"][...]
            self.weight = f["weight"][...].astype(np.float64)
            self.cold = f["cold"][...]
            self.reference = f["reference"][...]
            self.resolution = int(f.attrs["resolution"])
            self.unit = str(f.attrs.get("unit", "C"))
            h, w = f["frames"].shape[1:]
            from ..bake.projection import TexelTaps

            self.taps = TexelTaps(self.sample, f["tap_index"][...], f["tap_coefficient"][...], self.weight, None,
                                  (h, w))
            self.count = f["frames"].shape[0]
        except KeyError as exc:
            self.close()
            raise InputError(f"the stored stack {self.path} lacks {exc}: run thermal sequence again",
                             label or self.path) from None
        except BaseException:
            self.close()
            raise

    def values(self, rows=slice(None)) -> np.ndarray:
        """(frames, texels) float32 of the frames `rows` (a slice or increasing indices)."""
        frames = self.file["frames"][rows]
        if frames.ndim == 2:
            frames = frames[None]
        return self.taps.apply(frames)

    def texel_series(self, row: int, block: int = 256) -> np.ndarray:
        """(frames,) float64 values of one texel (its row among the stack's texels), read through
        its taps frame block by frame block (never the whole stack gathered)."""
        h, w = self.file["frames"].shape[1:]
        index, coefficient = self.taps.index[row], self.taps.coefficient[row].astype(np.float64)
        r, c = np.divmod(np.asarray(index, np.int64), w + 2)  # into the 1-pixel zero-padded frame
        inside = (r >= 1) & (r <= h) & (c >= 1) & (c <= w)
        out = np.empty(self.count)
        for start in range(0, self.count, block):
            frames = self.file["frames"][start:start + block].astype(np.float64)
            taps = np.zeros((len(frames), len(index)))
            taps[:, inside] = frames[:, r[inside] - 1, c[inside] - 1]
            out[start:start + len(frames)] = taps @ coefficient
        return out

    @property
    def valid(self) -> bool:
        return bool(self.file.id.valid)

    def close(self):
        if self.file.id.valid:
            self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
