"""Calibration: heated-target geometry, PnP and the rig, the radiometric line, emissivity."""

import cv2
import numpy as np
import pytest
from conftest import ROOT

from sample_scenes.calibration import generate as boards
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.calibration.geometric import calibrate_camera, pose_from_correspondences, rig_from_poses
from thermal_twin.thermal_addon.radiometry.probe_fit import emissivity_correct, fit_line


@pytest.fixture(scope="module", params=[("full_opencv", "FULL_OPENCV"), ("fisheye", "OPENCV_FISHEYE")])
def calibration(request, tmp_path_factory):
    variant, model = request.param
    folder = tmp_path_factory.mktemp(variant)
    truth = boards.generate(folder, variant)
    images = {p.name: cv2.imread(str(p), cv2.IMREAD_UNCHANGED).astype(np.float32)
              for p in sorted(folder.glob("board_*.png"))}
    assert all(im.dtype == np.float32 and im.max() > 10000 for im in images.values())  # 16-bit counts
    return truth, calibrate_camera(images, model, size=boards.SIZE, spacing=boards.SQUARE)


def test_heated_chessboard_recovers_the_camera(calibration):
    truth, result = calibration
    fx, fy = result.camera.focal
    assert fx == pytest.approx(truth.focal[0], rel=0.005) and fy == pytest.approx(truth.focal[1], rel=0.005)
    cx, cy = result.camera.principal_point
    assert abs(cx - truth.principal_point[0]) <= 2 and abs(cy - truth.principal_point[1]) <= 2
    assert result.rms_px <= 0.3
    assert not result.rejected and len(result.per_image_rms_px) == 20
    # the distortion itself: where the boards were seen (the central 60 % of the frame; the
    # corners are extrapolation), the calibrated model maps rays to the same pixels
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(128, 512, 500), rng.uniform(102, 410, 500)])
    rays = truth.ray_from_img(xy)
    assert np.max(np.abs(result.camera.img_from_cam(rays) - xy)) <= 0.5


def test_bad_images_are_rejected_with_a_reason(tmp_path):
    truth = boards.generate(tmp_path, "full_opencv", views=6)
    images = {p.name: cv2.imread(str(p), cv2.IMREAD_UNCHANGED).astype(np.float32)
              for p in sorted(tmp_path.glob("board_*.png"))}
    images["blank.png"] = np.full((512, 640), 12000.0, np.float32)
    images["small.png"] = np.zeros((100, 100), np.float32)
    result = calibrate_camera(images, "FULL_OPENCV", size=boards.SIZE, spacing=boards.SQUARE)
    assert result.rejected["blank.png"] == "pattern not found"
    assert "differs" in result.rejected["small.png"]
    assert result.camera.focal[0] == pytest.approx(truth.focal[0], rel=0.01)
    with pytest.raises(InputError, match="at least 3"):
        calibrate_camera({"blank.png": images["blank.png"]}, "FULL_OPENCV")


def _clicked_pairs(n_pairs, rng, noise_px=0.5):
    """Facade corners a user would click (windows, door, balcony) seen in each view: per view
    (noisy COLMAP pixels, world points, true thermal pose, RGB pose)."""
    from sample_scenes.facade import generate as facade

    cam = facade.THERMAL_CAMERA
    points = []
    for x0, x1, z0, z1 in list(facade.WINDOWS.values()) + [facade.DOOR]:
        points += [(x0, 0.0, z0), (x1, 0.0, z0), (x0, 0.0, z1), (x1, 0.0, z1)]
    x0, x1, z0, z1, depth = facade.BALCONY
    points += [(x0, -depth, z1), (x1, -depth, z1), (x0, -depth, z0), (x1, -depth, z0)]
    points = np.array(points)
    out = []
    for _, rgb_pose in facade.rgb_poses():
        pose = facade.THERMAL_FROM_RGB @ rgb_pose
        px = cam.img_from_cam(pose.apply(points))
        inside = np.all(np.isfinite(px), axis=1) & (px[:, 0] > 0) & (px[:, 0] < 640) & (px[:, 1] > 0) & (
            px[:, 1] < 512) & (pose.apply(points)[:, 2] > 0)
        idx = np.flatnonzero(inside)
        if len(idx) < n_pairs:
            continue
        pick = rng.choice(idx, n_pairs, replace=False)
        out.append((px[pick] + rng.normal(0, noise_px, (n_pairs, 2)), points[pick], pose, rgb_pose))
    return out


def test_pnp_over_the_facade_recovers_the_rig():
    from sample_scenes.facade import generate as facade

    cam = facade.THERMAL_CAMERA
    thermal, rgb = [], []
    for pixels, points, _, rgb_pose in _clicked_pairs(8, np.random.default_rng(5)):
        thermal.append(pose_from_correspondences(cam, pixels, points))
        rgb.append(rgb_pose)
    assert len(thermal) >= 20
    rig = rig_from_poses(thermal, rgb)
    assert np.linalg.norm(rig.translation - np.array(facade.RIG_T)) <= 0.01
    delta = rig.rotation @ facade.THERMAL_FROM_RGB.rotation.T
    angle = np.degrees(np.arccos(np.clip((np.trace(delta) - 1) / 2, -1, 1)))
    assert angle <= 0.2


def test_rig_average_drops_an_image_whose_rotation_is_wrong():
    """Nine images agree on the rig; a tenth has the right translation but a rotation 15 deg off
    (a bad PnP): the average is the nine images' rig, not pulled 1.5 deg towards the tenth."""
    from thermal_twin.thermal_addon.base.conventions import Rigid3, rotation_from_quaternion_wxyz

    def rot(axis, deg):
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        h = np.radians(deg) / 2
        return rotation_from_quaternion_wxyz(np.r_[np.cos(h), np.sin(h) * axis])

    rng = np.random.default_rng(2)
    rig = Rigid3(rot((0.2, 1.0, 0.1), 0.5), np.array([-0.045, 0.002, 0.01]))
    thermal, rgb = [], []
    for k in range(10):
        rgb_pose = Rigid3(rot(rng.normal(size=3), rng.uniform(0, 90)), rng.normal(0, 5, 3))
        noisy = Rigid3(rot(rng.normal(size=3), 0.02) @ rig.rotation, rig.translation + rng.normal(0, 1e-4, 3))
        if k == 6:
            noisy = Rigid3(rot((1.0, 0.0, 0.3), 15.0) @ rig.rotation, rig.translation)
        thermal.append(noisy @ rgb_pose)
        rgb.append(rgb_pose)
    got = rig_from_poses(thermal, rgb)
    delta = got.rotation @ rig.rotation.T
    angle = np.degrees(np.arccos(np.clip((np.trace(delta) - 1) / 2, -1, 1)))
    assert angle < 0.05
    assert np.linalg.norm(got.translation - rig.translation) < 5e-4


def test_focal_and_k1_refinement_from_clicked_pairs():
    """A thermal camera 3 % off in focal length and 0.05 off in k1: a dozen clicked pairs in ten
    views bring both back (the poses re-solved with them)."""
    from sample_scenes.facade import generate as facade
    from thermal_twin.thermal_addon.calibration.geometric import refine_focal_k1
    from thermal_twin.thermal_addon.camera.models import Camera

    true = facade.THERMAL_CAMERA
    p = list(true.params)
    p[0] *= 1.03
    p[1] *= 1.03
    p[4] += 0.05
    wrong = Camera(true.model, true.width, true.height, tuple(p))
    pairs = _clicked_pairs(12, np.random.default_rng(11))[::3][:10]
    assert len(pairs) == 10
    observations = [(px, pts) for px, pts, _, _ in pairs]
    poses = [pose_from_correspondences(wrong, px, pts) for px, pts in observations]
    result = refine_focal_k1(wrong, observations, poses)
    assert result.camera.params[0] == pytest.approx(true.params[0], rel=0.005)
    assert result.camera.params[1] / result.camera.params[0] == pytest.approx(true.params[1] / true.params[0])
    assert result.camera.params[4] == pytest.approx(true.params[4], abs=0.02)
    assert result.camera.params[2:4] == true.params[2:4] and result.camera.params[5:] == true.params[5:]
    assert result.rms_px < 0.8 < result.rms_px_before  # down to the 0.5 px click noise
    # the poses end as good as PnP with the true camera gets them from the same noisy clicks
    ours = [np.linalg.norm(r.centre - pose.centre) for r, (_, _, pose, _) in zip(result.poses, pairs)]
    best = [np.linalg.norm(pose_from_correspondences(true, px, pts).centre - pose.centre)
            for px, pts, pose, _ in pairs]
    before = [np.linalg.norm(p.centre - pose.centre) for p, (_, _, pose, _) in zip(poses, pairs)]
    assert np.median(ours) <= 1.5 * np.median(best) < np.median(before)


def test_pose_needs_six_pairs():
    from sample_scenes.facade import generate as facade

    with pytest.raises(InputError, match="at least 6"):
        pose_from_correspondences(facade.THERMAL_CAMERA, np.zeros((5, 2)), np.zeros((5, 3)))


def test_line_fit_by_hand_and_refusals():
    raw = np.array([1000.0, 2000.0, 3000.0, 4000.0])
    t = 0.04 * raw - 273.15
    fit = fit_line(raw, t)
    assert fit.slope == pytest.approx(0.04) and fit.intercept == pytest.approx(-273.15)
    assert fit.r2 == pytest.approx(1.0) and fit.rmse_c < 1e-9 and fit.loo_rmse_c < 1e-9
    with pytest.raises(InputError, match="at least 2"):
        fit_line([1.0], [2.0])
    with pytest.raises(InputError, match="no spread"):
        fit_line([5.0, 5.0, 5.0], [1.0, 2.0, 3.0])
    # an outlier is flagged (|residual| > 3 RMSE) on a line with 20 points and one gross error
    raw = np.linspace(9000, 12000, 20)
    t = 0.01 * raw - 100 + np.random.default_rng(1).normal(0, 0.02, 20)
    t[7] += 2.0
    assert fit_line(raw, t).outliers == [7]


def test_emissivity_textbook_values():
    assert emissivity_correct(25.0, 1.0, 10.0) == pytest.approx(25.0)
    # e = 0.9, T_refl = 20 C, T_app = 30 C: ((303.15^4 - 0.1 * 293.15^4) / 0.9)^(1/4) - 273.15
    expected = ((303.15**4 - 0.1 * 293.15**4) / 0.9) ** 0.25 - 273.15
    assert emissivity_correct(30.0, 0.9, 20.0) == pytest.approx(expected, abs=1e-9)
    # by hand: (8.4457e9 - 7.3851e8) / 0.9 = 8.5635e9, ^1/4 = 304.20 K
    assert expected == pytest.approx(31.05, abs=0.01)
    with pytest.raises(InputError):
        emissivity_correct(30.0, 0.0, 20.0)




def test_calibrate_command_writes_the_survey(tmp_path, capsys):
    import json
    import shutil
    import tomllib

    from thermal_twin.thermal_addon.app.cli import main

    truth = boards.generate(tmp_path / "targets", "full_opencv", views=8)
    survey = tmp_path / "survey.toml"
    shutil.copy(ROOT / "sample_scenes" / "facade" / "survey.toml", survey)
    before = tomllib.loads(survey.read_text())
    assert main(["calibrate", str(survey), "--targets", str(tmp_path / "targets"), "--size", "9x6",
                 "--spacing", "0.05", "--model", "FULL_OPENCV", "--write", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rms_px"] <= 0.3 and summary["written"]
    after = tomllib.loads(survey.read_text())
    assert after["thermal"]["camera"]["params"][0] == pytest.approx(truth.focal[0], rel=0.005)
    assert {k: v for k, v in after.items() if k != "thermal"} == {k: v for k, v in before.items() if k != "thermal"}
    assert main(["calibrate", str(survey), "--targets", str(tmp_path / "nope")]) == 2
