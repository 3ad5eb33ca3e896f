"""COLMAP models read with pycolmap into plain dataclasses (no bpy, no hand-written parser).

pycolmap reads binary and text models, COLMAP 3 layouts and COLMAP 4 layouts with rigs and
frames alike; in the COLMAP 4 layout an image's pose is its frame's pose composed with its
sensor's rig transform, which `Image.cam_from_world()` already does for us.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..base.conventions import Rigid3
from ..base.errors import InputError
from ..camera.models import Camera

_MODEL_FILES = ("cameras", "images", "points3D")


@dataclass
class ColmapImage:
    """One registered image. Only its observations (keypoints with a 3D point) are kept: an image
    can hold far more keypoints than observations, and nothing downstream needs the others."""

    image_id: int
    name: str
    camera_id: int
    cam_from_world: Rigid3
    points2d: np.ndarray  # (K, 2) COLMAP pixels of the observations
    point3d_ids: np.ndarray  # (K,) int64: the 3D point each observation sees
    point2d_idx: np.ndarray  # (K,) int64, ascending: the keypoint index of each observation
    num_points2d: int = 0  # all keypoints, observed or not

    def rows_of(self, point2d_idx) -> np.ndarray:
        """Observation rows of keypoint indices (as point tracks give them)."""
        return np.searchsorted(self.point2d_idx, point2d_idx)


@dataclass
class ColmapPoints:
    ids: np.ndarray  # (N,) int64
    xyz: np.ndarray  # (N, 3) float64
    rgb: np.ndarray  # (N, 3) uint8
    error: np.ndarray  # (N,) float64, mean reprojection error in pixels
    track_lengths: np.ndarray  # (N,) int64
    # Observations of all tracks, concatenated; point i owns rows offsets[i]:offsets[i+1].
    track_image_ids: np.ndarray
    track_point2d_idx: np.ndarray

    @property
    def track_offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.track_lengths)])

    def __len__(self) -> int:
        return len(self.ids)


@dataclass
class ColmapModel:
    path: Path
    cameras: dict[int, Camera]
    images: dict[int, ColmapImage]
    points: ColmapPoints
    layout: str = "colmap3"  # colmap3 | colmap4 (rigs and frames)
    format: str = "binary"
    extra: dict = field(default_factory=dict)

    def image_by_name(self, name: str) -> ColmapImage | None:
        for image in self.images.values():
            if image.name == name:
                return image
        return None


def model_format(folder: Path) -> str:
    """'binary' or 'text', from the files present; InputError naming what is missing."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("COLMAP model folder not found", folder)
    for ext, fmt in ((".bin", "binary"), (".txt", "text")):
        if all((folder / f"{name}{ext}").is_file() for name in _MODEL_FILES):
            return fmt
    present = sorted(p.name for p in folder.iterdir())
    raise InputError(
        "not a COLMAP model: expected cameras, images and points3D as .bin or .txt, found "
        + (", ".join(present) if present else "nothing"),
        folder,
    )


# the model read last and what its files were then (read_model): a bake reads its survey's model
# three times (pairing the views, building the scene, importing the cameras), 0.2 s each on the
# sample facade, most of it pycolmap's objects walked point by point in Python
_LAST_READ: list = [None, None]
_STATE_FILES = (*_MODEL_FILES, "rigs", "frames")  # what pycolmap reads of a model folder


def _files_state(folder: Path) -> tuple:
    """What tells a model's files apart from what they were: each model file's name and a digest
    of its bytes (not its mtime, which a coarse file system keeps to the second or two; hashing is
    some 20 times faster than reading the model). Other files in the folder are not read."""
    import hashlib

    state = []
    for entry in sorted(folder.iterdir()):
        if entry.stem in _STATE_FILES and entry.suffix in (".bin", ".txt") and entry.is_file():
            state.append((entry.name, hashlib.blake2b(entry.read_bytes(), digest_size=16).digest()))
    return (str(folder.resolve()), tuple(state))


def read_model(folder) -> ColmapModel:
    """Read a COLMAP sparse model; every failure is an InputError naming the folder and the cause.

    The model read last is given again while none of its folder's files has changed (their
    bytes); callers treat the model as read-only."""
    if folder is None:
        return _read_model(folder)
    folder = Path(folder)
    try:
        state = _files_state(folder)
    except OSError:
        return _read_model(folder)  # (it names what is wrong with the folder)
    if _LAST_READ[0] == state:
        return _LAST_READ[1]
    model = _read_model(folder)
    _LAST_READ[:] = [state, model]
    return model


def _read_model(folder) -> ColmapModel:
    import pycolmap

    if folder is None:  # a survey of explicit sequence poses has none; every other command needs one
        raise InputError("this needs [reconstruction] colmap (the survey gives none: it has only explicit "
                         "[[sequence]] poses)")
    folder = Path(folder)
    fmt = model_format(folder)
    if fmt == "binary":
        validate_binary_sizes(folder)
    reconstruction = pycolmap.Reconstruction()
    try:
        if fmt == "binary":
            reconstruction.read_binary(str(folder))
        else:
            reconstruction.read_text(str(folder))
    except Exception as exc:  # pycolmap raises IndexError/RuntimeError/ValueError on corrupt files
        raise InputError(f"COLMAP {fmt} model is corrupt or truncated ({type(exc).__name__}: {exc})", folder) from exc
    layout = "colmap4" if (folder / ("rigs" + (".bin" if fmt == "binary" else ".txt"))).is_file() else "colmap3"
    cameras = {cid: _camera_from_pycolmap(c, folder) for cid, c in reconstruction.cameras.items()}
    images = {}
    for iid, image in reconstruction.images.items():
        if not image.has_pose:
            continue
        if image.camera_id not in cameras:
            raise InputError(f"image {image.name!r} refers to missing camera {image.camera_id}", folder)
        images[iid] = _image_from_pycolmap(image, folder)
    points = _points_from_pycolmap(reconstruction)
    _check_observations(images, points, cameras, folder)
    return ColmapModel(folder, cameras, images, points, layout=layout, format=fmt)


def validate_binary_sizes(folder: Path):
    """Check that the record counts in every .bin file of the model (cameras, images, points3D,
    and COLMAP 4's rigs and frames) fit their file sizes exactly.

    pycolmap reads a truncated binary file without complaint (short reads leave garbage) or
    tries to allocate what a garbled count says; walking the length fields first turns both into
    a clear error. This reads only counts and skips the payloads: it is a size check, not a parser.
    """
    from ..camera.models import MODEL_NAMES_BY_ID, MODELS

    def walk(name, step):
        path = folder / name
        data = path.read_bytes()
        try:
            end = step(data)
        except (IndexError, ValueError, KeyError, struct.error) as exc:
            raise InputError(f"corrupt or truncated binary file ({exc})", path) from None
        if end != len(data):
            raise InputError(
                f"corrupt or truncated binary file: records end at byte {end}, file has {len(data)}", path
            )

    def cameras(buf):
        (n,), pos = struct.unpack_from("<Q", buf, 0), 8
        for _ in range(n):
            _cid, model_id, _w, _h = struct.unpack_from("<iiQQ", buf, pos)
            if model_id not in MODEL_NAMES_BY_ID:
                raise ValueError(f"unknown camera model id {model_id}")
            pos += 24 + 8 * MODELS[MODEL_NAMES_BY_ID[model_id]].num_params
        return _within(buf, pos)

    def images(buf):
        (n,), pos = struct.unpack_from("<Q", buf, 0), 8
        for _ in range(n):
            pos += 4 + 56 + 4
            nul = buf.index(b"\0", pos)  # on the bytes themselves: slicing would copy the rest of the file
            pos = nul + 1
            (num_points,) = struct.unpack_from("<Q", buf, pos)
            pos += 8 + 24 * _bounded(num_points, buf, pos, 24)
        return _within(buf, pos)

    def points(buf):
        (n,), pos = struct.unpack_from("<Q", buf, 0), 8
        for _ in range(n):
            pos += 8 + 24 + 3 + 8
            (track,) = struct.unpack_from("<Q", buf, pos)
            pos += 8 + 8 * _bounded(track, buf, pos, 8)
        return _within(buf, pos)

    def rigs(buf):
        (n,), pos = struct.unpack_from("<Q", buf, 0), 8
        for _ in range(n):
            (_rig_id, sensors), pos = struct.unpack_from("<II", buf, pos), pos + 8
            if sensors:
                pos += 8  # the reference sensor: type, id
            for _ in range(max(sensors - 1, 0)):
                _within(buf, pos + 9)
                (has_pose,) = struct.unpack_from("<B", buf, pos + 8)
                if has_pose not in (0, 1):
                    raise ValueError(f"a sensor's has-pose flag at byte {pos + 8} is {has_pose}, not 0 or 1")
                pos += 9 + 56 * has_pose
        return _within(buf, pos)

    def frames(buf):
        (n,), pos = struct.unpack_from("<Q", buf, 0), 8
        for _ in range(n):
            pos += 4 + 4 + 56
            (num_data,) = struct.unpack_from("<I", buf, pos)
            pos += 4 + 16 * _bounded(num_data, buf, pos + 4, 16)
        return _within(buf, pos)

    walk("cameras.bin", cameras)
    walk("images.bin", images)
    walk("points3D.bin", points)
    for name, step in (("rigs.bin", rigs), ("frames.bin", frames)):
        if (folder / name).is_file():
            walk(name, step)


def _bounded(count: int, buf, pos: int, size: int) -> int:
    if count * size > len(buf) - pos:
        raise ValueError(f"a count of {count} records at byte {pos} runs past the end of the file")
    return count


def _within(buf, pos: int) -> int:
    if pos > len(buf):
        raise ValueError(f"records run past the end of the file (byte {pos} of {len(buf)})")
    return pos


def _camera_from_pycolmap(camera, folder) -> Camera:
    try:
        return Camera(camera.model.name, int(camera.width), int(camera.height), tuple(camera.params))
    except InputError as exc:
        raise InputError(f"camera {camera.camera_id}: {exc}", folder) from None


def _image_from_pycolmap(image, folder) -> ColmapImage:
    pose = image.cam_from_world()
    quat = np.array(pose.rotation.quat, dtype=np.float64)
    rotation = np.array(pose.rotation.matrix(), dtype=np.float64)
    translation = np.array(pose.translation, dtype=np.float64)
    if not (np.all(np.isfinite(quat)) and abs(np.linalg.norm(quat) - 1.0) < 1e-6 and np.all(np.isfinite(translation))
            and np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6)):
        raise InputError(f"image {image.name!r} has no valid pose (quaternion {quat.tolist()}, "
                         f"translation {translation.tolist()}: not finite, or not a unit quaternion)", folder)
    rigid = Rigid3(rotation, translation)
    observed = image.get_observation_points2D()
    idx = np.array(image.get_observation_point2D_idxs(), dtype=np.int64)
    xy = np.array([p.xy for p in observed], dtype=np.float64).reshape(-1, 2)
    ids = np.array([p.point3D_id for p in observed], dtype=np.int64)
    order = np.argsort(idx, kind="stable")
    return ColmapImage(int(image.image_id), image.name, int(image.camera_id), rigid, xy[order], ids[order],
                       idx[order], int(image.num_points2D()))


def _points_from_pycolmap(reconstruction) -> ColmapPoints:
    n = reconstruction.num_points3D()
    ids = np.empty(n, dtype=np.int64)
    xyz = np.empty((n, 3), dtype=np.float64)
    rgb = np.empty((n, 3), dtype=np.uint8)
    error = np.empty(n, dtype=np.float64)
    lengths = np.empty(n, dtype=np.int64)
    track_images: list[int] = []
    track_idx: list[int] = []
    for i, (pid, point) in enumerate(reconstruction.points3D.items()):
        ids[i] = pid
        xyz[i] = point.xyz
        rgb[i] = point.color
        error[i] = point.error
        elements = point.track.elements
        lengths[i] = len(elements)
        for element in elements:
            track_images.append(element.image_id)
            track_idx.append(element.point2D_idx)
    return ColmapPoints(
        ids, xyz, rgb, error, lengths, np.array(track_images, dtype=np.int64), np.array(track_idx, dtype=np.int64)
    )


def _check_observations(images, points, cameras, folder):
    """Catch models whose numbers cannot be right: dangling references (a truncated text file
    reads without error but loses the points or images the others refer to), or keypoints far
    outside their image (camera sizes that do not belong to these images)."""
    referenced = np.concatenate([im.point3d_ids for im in images.values()] or [np.zeros(0)])
    missing = ~np.isin(referenced, points.ids)
    if missing.any():
        raise InputError(
            f"corrupt or truncated model: images refer to {int(missing.sum())} observations of 3D points "
            "that points3D does not have",
            folder,
        )
    unknown = ~np.isin(points.track_image_ids, np.fromiter(images.keys(), dtype=np.int64))
    if unknown.any():
        raise InputError(
            f"corrupt or truncated model: point tracks refer to {int(unknown.sum())} observations in images "
            "that the model does not have",
            folder,
        )
    for image in images.values():
        camera = cameras[image.camera_id]
        if len(image.points2d) == 0:
            continue
        margin = 0.5 * max(camera.width, camera.height)
        x, y = image.points2d[:, 0], image.points2d[:, 1]
        if (x.min() < -margin or y.min() < -margin or x.max() > camera.width + margin
                or y.max() > camera.height + margin):
            raise InputError(
                f"image {image.name!r} has keypoints far outside its {camera.width}x{camera.height} camera "
                "(camera size and images do not match)",
                folder,
            )


def project_points(model: ColmapModel, image: ColmapImage, xyz) -> np.ndarray:
    """World points -> COLMAP pixels of one image, through its full camera model (float64)."""
    camera = model.cameras[image.camera_id]
    return camera.img_from_cam(image.cam_from_world.apply(xyz))


def reprojection_errors(model: ColmapModel) -> np.ndarray:
    """Per observation (in track order): distance between the keypoint and its point's projection."""
    pts = model.points
    errors = np.empty(len(pts.track_image_ids), dtype=np.float64)
    point_of_obs = np.repeat(np.arange(len(pts)), pts.track_lengths)
    for image_id in np.unique(pts.track_image_ids):
        rows = np.flatnonzero(pts.track_image_ids == image_id)
        image = model.images[int(image_id)]
        projected = project_points(model, image, pts.xyz[point_of_obs[rows]])
        observed = image.points2d[image.rows_of(pts.track_point2d_idx[rows])]
        errors[rows] = np.linalg.norm(projected - observed, axis=1)
    return errors


def mean_reprojection_error(model: ColmapModel) -> float:
    """COLMAP's definition: the mean over 3D points of each point's mean error over its track."""
    pts = model.points
    per_obs = reprojection_errors(model)
    point_of_obs = np.repeat(np.arange(len(pts)), pts.track_lengths)
    per_point = np.bincount(point_of_obs, weights=per_obs, minlength=len(pts)) / np.maximum(pts.track_lengths, 1)
    return float(per_point[pts.track_lengths > 0].mean())
