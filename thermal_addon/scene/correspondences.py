"""2D-3D correspondences in the scene: clicked pixels and surface points -> thermal poses, the rig,
and refined focal length and k1 of the thermal camera (geometric_calibration does the maths)."""

from __future__ import annotations

import numpy as np
from mathutils import Matrix

from ..base.conventions import blender_matrix_world, cam_from_world_of_blender
from ..base.errors import InputError
from ..calibration.geometric import pose_from_correspondences, refine_focal_k1, rig_from_poses
from .projectors import projectors


def image_of(projector) -> str:
    return projector.data.thermal.camera.image_name or projector.name


def pairs_of(scene, image: str):
    """(pixels (n, 2), points (n, 3)) of the complete pairs of one image."""
    rows = [c for c in scene.thermal.correspondences if c.image == image and c.has_pixel and c.has_point]
    return (np.array([tuple(c.pixel) for c in rows], np.float64).reshape(-1, 2),
            np.array([tuple(c.point) for c in rows], np.float64).reshape(-1, 3))


def add_point(scene, image: str, point):
    """A new pair for `image` with its surface point; the pixel is picked next."""
    if not np.isfinite(point).all():
        raise InputError(f"correspondence point {tuple(point)} is not a finite location")
    row = scene.thermal.correspondences.add()
    row.image, row.point, row.has_point = image, point, True
    return row


def set_pixel(scene, image: str, pixel):
    """The pixel of the oldest pair of `image` still without one (or a new pair)."""
    if not np.isfinite(pixel).all():
        raise InputError(f"correspondence pixel {tuple(pixel)} of {image} is not a finite pixel")
    for row in scene.thermal.correspondences:
        if row.image == image and not row.has_pixel:
            break
    else:
        row = scene.thermal.correspondences.add()
        row.image = image
    row.pixel, row.has_pixel = pixel, True
    return row


def _set_pose(projector, cam_from_world):
    projector.matrix_world = Matrix(blender_matrix_world(cam_from_world).tolist())


def _reprojection_rms(camera, pose, pixels, points) -> float:
    err = camera.img_from_cam(pose.apply(points)) - pixels
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def solve_pose(scene, projector) -> float:
    """The projector's pose from its image's pairs (>= 6); returns the reprojection RMS in pixels."""
    pose, rms = _solved_pose(scene, projector)
    _set_pose(projector, pose)
    return rms


def _solved_pose(scene, projector):
    """(cam_from_world, reprojection RMS in pixels) from the projector's pairs; the projector is not moved."""
    camera = projector.data.thermal.camera.to_camera()
    pixels, points = pairs_of(scene, image_of(projector))
    pose = pose_from_correspondences(camera, pixels, points)
    return pose, _reprojection_rms(camera, pose, pixels, points)


def _solvable(scene):
    return [p for p in projectors(scene) if len(pairs_of(scene, image_of(p))[0]) >= 6]


def refine_camera(scene, refine_k1: bool = True):
    """Focal length (and k1) of the thermal camera from every image with >= 6 pairs, with their
    poses; every projector of that camera model gets the refined intrinsics."""
    solvable = _solvable(scene)
    if not solvable:
        raise InputError("no projector has 6 clicked pairs yet")
    camera = solvable[0].data.thermal.camera.to_camera()
    observations = [pairs_of(scene, image_of(p)) for p in solvable]
    poses = [pose_from_correspondences(camera, px, pts) for px, pts in observations]
    result = refine_focal_k1(camera, observations, poses, refine_k1=refine_k1)
    for p in projectors(scene):
        if p.data.thermal.camera.to_camera() == camera:
            p.data.thermal.camera.set_camera(result.camera)
    for p, pose in zip(solvable, result.poses):
        _set_pose(p, pose)
    return result


def rig_of(projector):
    """thermal_from_rgb as the projector sits now against its RGB camera (its parent)."""
    if projector.parent is None or projector.parent.type != "CAMERA":
        raise InputError(f"{projector.name!r} has no RGB camera parent: it has no rig")
    thermal = cam_from_world_of_blender(np.array(projector.matrix_world))
    return thermal @ cam_from_world_of_blender(np.array(projector.parent.matrix_world)).inverse()


def place_by_rig(scene, rig) -> int:
    """Every projector with an RGB camera parent placed by the rig; returns how many."""
    moved = 0
    for p in projectors(scene):
        if p.parent is not None and p.parent.type == "CAMERA":
            _set_pose(p, rig @ cam_from_world_of_blender(np.array(p.parent.matrix_world)))
            moved += 1
    return moved


def solve_rig(scene):
    """thermal_from_rgb from the solved projectors and their RGB cameras (parents); every projector
    with a parent camera is then placed by the rig. Returns the rig."""
    solvable = [p for p in _solvable(scene) if p.parent is not None and p.parent.type == "CAMERA"]
    if not solvable:
        raise InputError("no projector with an RGB camera parent has 6 clicked pairs yet")
    # every pose solved before any projector moves: one refused image (a line of points) moves none
    thermal = [_solved_pose(scene, p)[0] for p in solvable]
    rgb = [cam_from_world_of_blender(np.array(p.parent.matrix_world)) for p in solvable]
    rig = rig_from_poses(thermal, rgb)
    place_by_rig(scene, rig)
    return rig
