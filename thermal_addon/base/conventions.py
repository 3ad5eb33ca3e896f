"""The coordinate conventions of DESIGN.md, each converted in exactly one place.

- COLMAP camera frame: x right, y down, z forward; X_cam = R X_world + t (cam_from_world).
- Blender camera frame: looks along -Z with +Y up, so a Blender camera's matrix_world is
  inverse(cam_from_world) @ diag(1, -1, -1, 1).
- Pixels: COLMAP puts the centre of the top-left pixel at (0.5, 0.5); OpenCV at (0, 0).
- Rig: X_thermal = R_rel X_rgb + t_rel, so thermal_from_world = thermal_from_rgb o rgb_from_world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Flips COLMAP camera axes (y down, z forward) to Blender camera axes (y up, looking down -z).
BLENDER_FROM_COLMAP_CAMERA = np.diag([1.0, -1.0, -1.0])


def opencv_from_colmap_pixels(xy):
    """COLMAP pixel coordinates -> OpenCV pixel coordinates (half a pixel up and left)."""
    return np.asarray(xy, dtype=np.float64) - 0.5


def colmap_from_opencv_pixels(xy):
    return np.asarray(xy, dtype=np.float64) + 0.5


def rotation_from_quaternion_wxyz(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_wxyz_from_rotation(r) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, stable for any angle)."""
    r = np.asarray(r, dtype=np.float64)
    trace = np.trace(r)
    candidates = [trace, r[0, 0], r[1, 1], r[2, 2]]
    i = int(np.argmax(candidates))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q if q[0] >= 0 else -q


@dataclass(frozen=True)
class Rigid3:
    """A rigid transform b_from_a: X_b = rotation @ X_a + translation."""

    rotation: np.ndarray
    translation: np.ndarray

    @staticmethod
    def identity() -> Rigid3:
        return Rigid3(np.eye(3), np.zeros(3))

    @staticmethod
    def from_quaternion(q_wxyz, translation) -> Rigid3:
        return Rigid3(rotation_from_quaternion_wxyz(q_wxyz), np.asarray(translation, dtype=np.float64))

    @staticmethod
    def from_matrix(m) -> Rigid3:
        m = np.asarray(m, dtype=np.float64)
        return Rigid3(m[:3, :3].copy(), m[:3, 3].copy())

    def apply(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        return p @ self.rotation.T + self.translation

    def inverse(self) -> Rigid3:
        rt = self.rotation.T
        return Rigid3(rt, -rt @ self.translation)

    def __matmul__(self, other: Rigid3) -> Rigid3:
        """(c_from_b @ b_from_a) is c_from_a."""
        return Rigid3(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    @property
    def quaternion_wxyz(self) -> np.ndarray:
        return quaternion_wxyz_from_rotation(self.rotation)

    @property
    def centre(self) -> np.ndarray:
        """Where the origin of frame b sits in frame a (for cam_from_world: the camera centre)."""
        return -self.rotation.T @ self.translation


def rotation_angle_deg(rotation) -> float:
    """The angle of a rotation matrix, degrees."""
    return float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0))))


def blender_matrix_world(cam_from_world: Rigid3) -> np.ndarray:
    """The matrix_world of a Blender camera (or spot light) that looks like this COLMAP camera."""
    m = cam_from_world.inverse().matrix()
    m[:3, :3] = m[:3, :3] @ BLENDER_FROM_COLMAP_CAMERA
    return m


def cam_from_world_of_blender(matrix_world) -> Rigid3:
    """Inverse of blender_matrix_world (scale is dropped: camera matrices carry none)."""
    m = np.array(matrix_world, dtype=np.float64)
    r = m[:3, :3]
    r = r / np.linalg.norm(r, axis=0, keepdims=True)
    world_from_cam = Rigid3(r @ BLENDER_FROM_COLMAP_CAMERA, m[:3, 3])
    return world_from_cam.inverse()


def thermal_from_world(thermal_from_rgb: Rigid3, rgb_from_world: Rigid3) -> Rigid3:
    return thermal_from_rgb @ rgb_from_world
