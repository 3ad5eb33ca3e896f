"""Every convention of DESIGN.md pinned with a point computed by hand."""

import numpy as np

from thermal_twin.thermal_addon.base.conventions import (
    Rigid3,
    blender_matrix_world,
    cam_from_world_of_blender,
    quaternion_wxyz_from_rotation,
    rotation_from_quaternion_wxyz,
    thermal_from_world,
)
from thermal_twin.thermal_addon.camera.models import Camera


def test_cam_from_world_maps_world_to_camera():
    # A camera at C = (1, 2, 3) with identity rotation: X_cam = X - C, so t = -C.
    pose = Rigid3(np.eye(3), np.array([-1.0, -2.0, -3.0]))
    assert np.allclose(pose.apply([1.0, 2.0, 8.0]), [0, 0, 5])
    assert np.allclose(pose.centre, [1, 2, 3])


def test_blender_camera_matrix_by_hand():
    # COLMAP camera at the origin looking down world +Z with image y along world +Y.
    m = blender_matrix_world(Rigid3.identity())
    assert np.allclose(m, np.diag([1.0, -1.0, -1.0, 1.0]))
    view_dir = m[:3, :3] @ [0, 0, -1]  # Blender cameras look along local -Z
    up = m[:3, :3] @ [0, 1, 0]  # and +Y is up in the picture
    assert np.allclose(view_dir, [0, 0, 1]) and np.allclose(up, [0, -1, 0])


def test_blender_matrix_round_trip():
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    pose = Rigid3.from_quaternion(q, rng.normal(size=3))
    back = cam_from_world_of_blender(blender_matrix_world(pose))
    assert np.allclose(back.rotation, pose.rotation, atol=1e-12)
    assert np.allclose(back.translation, pose.translation, atol=1e-12)


def test_quaternion_round_trip_and_hand_value():
    # 90 deg about z: (w, x, y, z) = (cos 45, 0, 0, sin 45) maps x to y.
    r = rotation_from_quaternion_wxyz([np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    assert np.allclose(r @ [1, 0, 0], [0, 1, 0])
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        assert np.allclose(quaternion_wxyz_from_rotation(rotation_from_quaternion_wxyz(q)), q)


def test_rig_sign_h20t_example():
    # DESIGN.md: X_ir = R X + t + (d, 0, 0), d = 4.5 cm: t_rel = (0.045, 0, 0), IR centre at x = -0.045.
    rgb_from_world = Rigid3.identity()
    rig = Rigid3(np.eye(3), np.array([0.045, 0.0, 0.0]))
    thermal = thermal_from_world(rig, rgb_from_world)
    assert np.allclose(thermal.centre, [-0.045, 0, 0])
    # A point 5 m straight ahead of the IR centre lands on the thermal principal point.
    cam = Camera("PINHOLE", 640, 512, [500.0, 500.0, 320.0, 256.0])
    assert np.allclose(cam.img_from_cam(thermal.apply([[-0.045, 0.0, 5.0]])), [[320.0, 256.0]])
    # The same point seen by the RGB camera sits 4.5 cm to the left: x = 320 - 500 * 0.045 / 5.
    assert np.allclose(cam.img_from_cam(rgb_from_world.apply([[-0.045, 0.0, 5.0]])), [[315.5, 256.0]])


def test_rig_composition_order():
    # thermal_from_world = thermal_from_rgb o rgb_from_world: apply the RGB pose first.
    rng = np.random.default_rng(4)
    rgb = Rigid3.from_quaternion(rng.normal(size=4), rng.normal(size=3))
    rig = Rigid3.from_quaternion([1, 0.01, -0.005, 0.003], [0.05, -0.01, 0.002])
    x = rng.normal(size=(10, 3))
    assert np.allclose(thermal_from_world(rig, rgb).apply(x), rig.apply(rgb.apply(x)))
