"""The rig of RGB + thermal pairs: the hand-eye solve between two reconstructions and the rig
bundle adjustment, on poses and tracks made from the facade's known rig (no SfM, fast)."""

import numpy as np
import pytest

from sample_scenes import kit
from sample_scenes.facade_pairs import generate as pairs
from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.calibration.rig_pairs import _rotation, refine_rig, rig_from_pairs
from thermal_twin.thermal_addon.camera.models import Camera
from thermal_twin.thermal_addon.geo.georeference import Similarity

TRUTH = pairs.THERMAL_FROM_RGB
POSES = pairs.facade.rgb_poses()


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1.0, 1.0))))


def _thermal_model(similarity: Similarity, rng, centre_noise=0.0, angle_noise=0.0):
    """Each pair's thermal_from_world as a thermal-only SfM would give it: in the frame
    similarity(RGB frame), with pose noise."""
    out = {}
    for name, rgb in POSES:
        pose = TRUTH @ rgb
        rotation = _rotation(rng.normal(0, angle_noise, 3)) @ pose.rotation @ similarity.rotation.T
        translation = -rotation @ similarity.translation + similarity.scale * (pose.translation +
                                                                               rng.normal(0, centre_noise, 3))
        out[name] = Rigid3(rotation, translation)
    return out


def test_hand_eye_recovers_the_rig_through_an_unknown_similarity():
    rng = np.random.default_rng(1)
    similarity = Similarity(0.37, _rotation([0.3, -1.2, 0.5]), np.array([3.0, -1.0, 2.0]))
    thermal = _thermal_model(similarity, rng)
    solution = rig_from_pairs(dict(POSES), thermal, depth=6.0)
    # exact poses: only the weak prior on the offset (rig_pairs.PRIOR_WEIGHT) biases it, by < 0.01 %
    assert np.allclose(solution.rig.translation, TRUTH.translation, atol=5e-6)
    assert _angle_deg(solution.rig.rotation, TRUTH.rotation) < 1e-4
    assert solution.rgb_to_thermal.scale == pytest.approx(0.37, rel=1e-7)
    assert solution.angle_deg == pytest.approx(0.5, abs=1e-5)
    assert not solution.left_out


def test_hand_eye_names_and_leaves_out_a_wrong_pose():
    rng = np.random.default_rng(2)
    similarity = Similarity(2.5, _rotation([0.0, 0.4, 0.0]), np.array([0.0, 5.0, 0.0]))
    thermal = _thermal_model(similarity, rng, centre_noise=0.002, angle_noise=1e-4)
    bad = thermal["IMG_0005"]
    thermal["IMG_0005"] = Rigid3(bad.rotation, bad.translation + 0.8)
    solution = rig_from_pairs(dict(POSES), thermal, depth=6.0)
    assert list(solution.left_out) == ["IMG_0005"]
    # 2 mm of centre noise per pose over 41 pairs
    assert np.linalg.norm(solution.rig.translation - TRUTH.translation) < 0.004
    assert _angle_deg(solution.rig.rotation, TRUTH.rotation) < 0.02


def test_hand_eye_needs_three_pairs():
    with pytest.raises(InputError, match="at least 3 pairs"):
        rig_from_pairs(dict(POSES[:2]), dict(POSES[:2]), depth=6.0)


def test_rig_bundle_adjustment_recovers_rig_and_intrinsics_from_tracks():
    """Tracks of surface points seen through the true rig and camera with 0.3 px noise; the
    refinement starts 1.5 cm, 0.3 deg and 3 px (principal point) away, as the hand-eye solve of a
    planar facade can leave it, and comes back."""
    rng = np.random.default_rng(3)
    cs = pairs.charts()
    points, _ = kit.surface_samples(cs, 12.0, rng)
    renderer = kit.Renderer(cs, pairs.temperature, -20.0)
    cam = pairs.THERMAL_CAMERA
    image, track, xy = [], [], []
    for i, (_, rgb) in enumerate(POSES):
        pose = TRUTH @ rgb
        px = cam.img_from_cam(pose.apply(points))
        ok = np.all(np.isfinite(px), axis=1) & (px[:, 0] > 0) & (px[:, 0] < cam.width) & (px[:, 1] > 0) & (
            px[:, 1] < cam.height) & renderer.visible(points, pose.centre)
        image.append(np.full(ok.sum(), i))
        track.append(np.flatnonzero(ok))
        xy.append(px[ok] + rng.normal(0, 0.3, (ok.sum(), 2)))
    image, track, xy = np.concatenate(image), np.concatenate(track), np.concatenate(xy)
    _, track = np.unique(track, return_inverse=True)
    start_rig = Rigid3(_rotation(np.radians([0.2, -0.2, 0.1])) @ TRUTH.rotation,
                       TRUTH.translation + np.array([0.01, -0.005, 0.01]))
    p = np.array(cam.params)
    p[2] += 3.0
    p[0] *= 1.004
    start_cam = Camera(cam.model, cam.width, cam.height, tuple(p))
    ref = refine_rig(start_rig, start_cam, [rgb for _, rgb in POSES], image, track, xy, depth=6.0)
    # the noise less what the fit absorbs: 3 per point and the rig's and camera's 14 of 2 per observation
    dof = 2 * ref.observations - 3 * ref.points - 14
    assert ref.rms_px == pytest.approx(0.3 * np.sqrt(dof / (2 * ref.observations)), rel=0.05)
    assert ref.rms_px_before > 2 * ref.rms_px  # the start is measurably off even with its points re-triangulated
    assert np.linalg.norm(ref.rig.translation - TRUTH.translation) < 0.002
    assert _angle_deg(ref.rig.rotation, TRUTH.rotation) < 0.02
    assert ref.camera.params[2] == pytest.approx(cam.params[2], abs=0.5)
    assert ref.camera.params[0] == pytest.approx(cam.params[0], rel=5e-4)
