"""Import a COLMAP model into the scene: cameras, points, backgrounds, collections. All or nothing."""

from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ..base.errors import InputError
from ..io.colmap import read_model
from .camera_objects import create_camera
from .collections import kind_collection
from .transaction import atomic


@dataclass
class ImportResult:
    cameras: list
    points: object
    model: object


def typical_spacing(centres: np.ndarray) -> float:
    """Median distance between neighbouring camera centres: the scale for display sizes."""
    if len(centres) < 2:
        return 1.0
    d = np.linalg.norm(centres[:, None, :] - centres[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def import_colmap(path, rgb_images=None, point_radius=None, import_points=True) -> ImportResult:
    model = read_model(path)  # every file problem surfaces here, before the scene is touched
    rgb_dir = Path(rgb_images) if rgb_images else None
    if rgb_dir is not None and not rgb_dir.is_dir():
        raise InputError("RGB image folder not found", rgb_dir)
    centres = np.array([im.cam_from_world.centre for im in model.images.values()]).reshape(-1, 3)
    spacing = typical_spacing(centres)
    with atomic() as txn:
        cam_coll = kind_collection("Cameras", txn)
        cameras = []
        for image in sorted(model.images.values(), key=lambda im: im.name):
            camera = model.cameras[image.camera_id]
            obj = create_camera(
                Path(image.name).stem, camera, image.cam_from_world, cam_coll, txn, display_size=0.3 * spacing
            )
            data = obj.data.thermal
            data.image_name, data.image_id, data.camera_id = image.name, image.image_id, image.camera_id
            if rgb_dir is not None:
                _add_background(obj, rgb_dir / image.name, txn)
            cameras.append(obj)
        points = None
        if import_points and len(model.points):
            from .point_cloud import create_point_cloud

            radius = point_radius if point_radius else 0.05 * spacing
            points = create_point_cloud(
                "Sparse Points",
                model.points.xyz,
                model.points.rgb,
                kind_collection("Points", txn),
                txn,
                radius=radius,
                error=model.points.error,
            )
    return ImportResult(cameras, points, model)


def _add_background(obj, image_path: Path, txn):
    if not image_path.is_file():
        return
    existing = {im.as_pointer() for im in bpy.data.images}
    image = bpy.data.images.load(str(image_path), check_existing=True)
    if image.as_pointer() not in existing:
        txn.track(image)
    obj.data.show_background_images = True
    background = obj.data.background_images.new()
    background.image = image
    background.alpha = 0.7
