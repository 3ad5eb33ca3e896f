"""Geometric calibration of the thermal camera: heated targets, 2D-3D correspondences, the rig.

All pixel coordinates at this module's boundary are COLMAP's (pixel centre at +0.5); OpenCV's
convention is used only inside, converted through conventions.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base.conventions import (
    Rigid3,
    colmap_from_opencv_pixels,
    opencv_from_colmap_pixels,
    quaternion_wxyz_from_rotation,
)
from ..base.errors import InputError
from ..camera.models import Camera

CALIBRATION_MODELS = ("OPENCV", "FULL_OPENCV", "OPENCV_FISHEYE")


def to_8bit(image: np.ndarray, invert: bool = False) -> np.ndarray:
    """16-bit or float thermal image -> 8-bit for detection (1st-99th percentile stretch)."""
    finite = image[np.isfinite(image)]
    lo, hi = np.percentile(finite, [1, 99]) if finite.size else (0.0, 1.0)
    scaled = np.clip((np.nan_to_num(image, nan=lo) - lo) / max(hi - lo, 1e-9), 0, 1)
    if invert:
        scaled = 1.0 - scaled
    return (scaled * 255).round().astype(np.uint8)


def detect_pattern(image: np.ndarray, pattern: str, size: tuple[int, int]) -> np.ndarray | None:
    """Corner/centre positions (N, 2, COLMAP pixels) of a heated target, or None when not found.

    Both polarities are tried: a target can be warmer or colder than its background.
    """
    import cv2

    for invert in (False, True):
        gray = to_8bit(image, invert)
        if pattern == "chessboard":
            found, corners = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_ACCURACY)
            if not found:
                found, corners = cv2.findChessboardCorners(gray, size)
                if found:
                    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                                               (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4))
        elif pattern == "circles":
            found, corners = cv2.findCirclesGrid(255 - gray, size, flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
        else:
            raise InputError(f"unknown calibration pattern {pattern!r} (chessboard or circles)")
        if found:
            return colmap_from_opencv_pixels(corners.reshape(-1, 2))
    return None


def pattern_points(pattern: str, size: tuple[int, int], spacing: float) -> np.ndarray:
    cols, rows = size
    if pattern == "chessboard":
        grid = np.array([[c, r, 0.0] for r in range(rows) for c in range(cols)])
    else:  # asymmetric circles: every other row shifted by half a spacing
        grid = np.array([[2 * c + r % 2, r, 0.0] for r in range(rows) for c in range(cols)])
    return (grid * spacing).astype(np.float64)


@dataclass
class CalibrationResult:
    camera: Camera
    rms_px: float
    per_image_rms_px: dict
    rejected: dict = field(default_factory=dict)  # image name -> reason


def calibrate_camera(images: dict, model: str, pattern: str = "chessboard", size=(9, 6), spacing=0.05,
                     max_image_rms_px: float = 1.0) -> CalibrationResult:
    """cv2.calibrateCamera (OPENCV, FULL_OPENCV via CALIB_RATIONAL_MODEL) or cv2.fisheye.calibrate.

    images maps names to 2D arrays. Images without a detection, or whose RMS after a first fit
    exceeds max_image_rms_px, are rejected with the reason, and the fit is redone without them.
    """
    if model not in CALIBRATION_MODELS:
        raise InputError(f"calibration supports {', '.join(CALIBRATION_MODELS)}, not {model!r}")
    rejected, detections, shape = {}, {}, None
    for name, image in images.items():
        shape = shape or image.shape
        if image.shape != shape:
            rejected[name] = f"size {image.shape[1]}x{image.shape[0]} differs from {shape[1]}x{shape[0]}"
            continue
        corners = detect_pattern(image, pattern, tuple(size))
        if corners is None:
            rejected[name] = "pattern not found"
        else:
            detections[name] = corners
    if len(detections) < 3:
        raise InputError(f"calibration needs at least 3 images with the pattern, found {len(detections)}")
    height, width = shape
    obj = pattern_points(pattern, tuple(size), spacing)
    camera, rms, per_image = _fit(model, detections, obj, width, height)
    bad = {n: e for n, e in per_image.items() if e > max_image_rms_px}
    if bad and len(detections) - len(bad) >= 3:
        for n, e in bad.items():
            rejected[n] = f"reprojection RMS {e:.2f} px above {max_image_rms_px} px"
            detections.pop(n)
        camera, rms, per_image = _fit(model, detections, obj, width, height)
    return CalibrationResult(camera, rms, per_image, rejected)


def _fit(model, detections, obj, width, height):
    import cv2

    names = list(detections)
    img_pts = [opencv_from_colmap_pixels(detections[n]).reshape(-1, 1, 2).astype(np.float32) for n in names]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    if model == "OPENCV_FISHEYE":
        obj_pts = [obj.reshape(-1, 1, 3) for _ in names]
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        rms, k, d, rvecs, tvecs = cv2.fisheye.calibrate(obj_pts, img_pts, (width, height), None, None,
                                                       flags=flags, criteria=criteria)
        params = (k[0, 0], k[1, 1], k[0, 2] + 0.5, k[1, 2] + 0.5, *d.ravel()[:4])
    else:
        obj_pts = [obj.astype(np.float32) for _ in names]
        flags = cv2.CALIB_RATIONAL_MODEL if model == "FULL_OPENCV" else cv2.CALIB_FIX_K3
        rms, k, d, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, (width, height), None, None, flags=flags,
                                                      criteria=criteria)
        d = d.ravel()
        extra = d[:8] if model == "FULL_OPENCV" else d[:4]
        params = (k[0, 0], k[1, 1], k[0, 2] + 0.5, k[1, 2] + 0.5, *extra)
    camera = Camera(model, width, height, tuple(float(p) for p in params))
    per_image = {}
    for name, pts, rvec, tvec in zip(names, img_pts, rvecs, tvecs):
        pose = Rigid3(cv2.Rodrigues(rvec)[0], np.asarray(tvec, np.float64).ravel())
        projected = camera.img_from_cam(pose.apply(obj))
        err = projected - colmap_from_opencv_pixels(pts.reshape(-1, 2))
        per_image[name] = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return camera, float(rms), per_image


COLLINEAR_RATIO = 0.02  # second over first singular value of the centred points: below it, a line


def pose_from_correspondences(camera: Camera, pixels, points, refine: bool = True) -> Rigid3:
    """cam_from_world of one image from >= 6 pixel (COLMAP) <-> world point pairs.

    The pixels are first undistorted through the exact camera model, so solvePnP works on the
    normalized image plane (identity K, no distortion) and the full model is kept.
    """
    import cv2

    pixels = np.asarray(pixels, np.float64).reshape(-1, 2)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(pixels) < 6 or len(pixels) != len(points):
        raise InputError(f"a pose needs at least 6 matching 2D-3D pairs, got {len(pixels)} and {len(points)}")
    bad = np.flatnonzero(~(np.isfinite(pixels).all(axis=1) & np.isfinite(points).all(axis=1)))
    if bad.size:
        raise InputError(f"pair(s) {', '.join(str(i + 1) for i in bad[:5])} hold a non-finite pixel or point")
    # A line of points leaves the rotation about it free: solvePnP still returns a pose, a wrong one.
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if spread[0] == 0 or spread[1] < COLLINEAR_RATIO * spread[0]:
        raise InputError(f"the {len(points)} surface points lie (almost) on one line, which does not fix a pose: "
                         "pick points spread over the surface, not along one edge")
    normalized = camera.cam_from_img(pixels)
    ok = np.all(np.isfinite(normalized), axis=1)
    if ok.sum() < 6:
        raise InputError("fewer than 6 of the clicked pixels lie inside the camera model's domain")
    k = np.eye(3)
    found, rvec, tvec = cv2.solvePnP(points[ok], normalized[ok], k, None, flags=cv2.SOLVEPNP_SQPNP)
    if not found:
        raise InputError("solvePnP found no pose for these correspondences")
    if refine:
        rvec, tvec = cv2.solvePnPRefineLM(points[ok], normalized[ok], k, None, rvec, tvec)
    return Rigid3(cv2.Rodrigues(rvec)[0], tvec.ravel())


def rig_from_poses(thermal_from_world: list[Rigid3], rgb_from_world: list[Rigid3]) -> Rigid3:
    """Robust average of thermal_from_rgb = thermal_from_world o inverse(rgb_from_world) over images.

    An image is dropped when its rotation or its translation lies farther than 3 median
    deviations from the median (angle to the normalised component-wise median quaternion, distance
    to the component-wise median translation); the rest give a sign-aligned quaternion mean and
    the median translation.
    """
    from ..base.conventions import rotation_from_quaternion_wxyz

    rigs = [t @ r.inverse() for t, r in zip(thermal_from_world, rgb_from_world)]
    if not rigs:
        raise InputError("no image poses to average into a rig")
    q = np.array([quaternion_wxyz_from_rotation(r.rotation) for r in rigs])
    q *= np.sign(q @ q[0])[:, None]
    q_med = np.median(q, axis=0)
    q_med /= np.linalg.norm(q_med)
    angle = 2 * np.arccos(np.clip(np.abs(q @ q_med), 0.0, 1.0))
    t = np.array([r.translation for r in rigs])
    dev = np.linalg.norm(t - np.median(t, axis=0), axis=1)
    keep = (angle <= 3 * max(np.median(angle), 1e-9)) & (dev <= 3 * max(np.median(dev), 1e-12))
    q_mean = q[keep].mean(axis=0)
    q_mean /= np.linalg.norm(q_mean)
    return Rigid3(rotation_from_quaternion_wxyz(q_mean), np.median(t[keep], axis=0))


@dataclass
class IntrinsicsRefinement:
    camera: Camera
    poses: list  # refined cam_from_world per image
    rms_px: float
    rms_px_before: float
    iterations: int


def refine_focal_k1(camera: Camera, observations, poses, refine_k1: bool = True,
                    iterations: int = 50) -> IntrinsicsRefinement:
    """Bundle-adjust the focal length (fx and fy scaled together) and k1 with every image's pose.

    observations: per image (pixels (n, 2) COLMAP, world points (n, 3)); poses: the images' initial
    cam_from_world (e.g. from pose_from_correspondences). Levenberg-Marquardt on the exact camera
    model (any COLMAP model; k1 is its first distortion parameter), numeric Jacobian. The other
    intrinsics stay as they are: a few clicked pairs cannot pin down more.
    """
    spec = camera.spec
    if spec.num_focal == 0:
        raise InputError(f"{camera.model} has no focal length to refine")
    k1_index = spec.extra_start if refine_k1 and spec.extra_start < spec.num_params else None
    if refine_k1 and k1_index is None:
        raise InputError(f"{camera.model} has no distortion parameter k1 to refine")
    pix = [np.asarray(p, np.float64).reshape(-1, 2) for p, _ in observations]
    pts = [np.asarray(w, np.float64).reshape(-1, 3) for _, w in observations]
    if not pix or any(len(p) < 6 or len(p) != len(w) for p, w in zip(pix, pts)) or len(poses) != len(pix):
        raise InputError("every image needs at least 6 matching 2D-3D pairs and a pose to refine the focal length")
    import cv2

    base = np.array(camera.params)

    def unpack(x):
        params = base.copy()
        params[: spec.num_focal] *= x[0]
        if k1_index is not None:
            params[k1_index] = x[1]
        cam = Camera(camera.model, camera.width, camera.height, tuple(params))
        off = 2 if k1_index is not None else 1
        rigs = [Rigid3(cv2.Rodrigues(x[off + 6 * i: off + 6 * i + 3])[0], x[off + 6 * i + 3: off + 6 * i + 6])
                for i in range(len(pix))]
        return cam, rigs

    def residuals(x):
        cam, rigs = unpack(x)
        out = []
        for p, w, rig in zip(pix, pts, rigs):
            out.append((cam.img_from_cam(rig.apply(w)) - p).ravel())
        r = np.concatenate(out)
        return np.where(np.isfinite(r), r, 1e3)

    x = [1.0] + ([base[k1_index]] if k1_index is not None else [])
    for pose in poses:
        x += list(cv2.Rodrigues(pose.rotation)[0].ravel()) + list(pose.translation)
    x = np.array(x, np.float64)
    r = residuals(x)
    rms_before = float(np.sqrt(np.mean(r**2) * 2))
    lam, it = 1e-3, 0
    steps = np.full(len(x), 1e-6)
    for it in range(1, iterations + 1):  # noqa: B007 - the count is reported
        jac = np.empty((len(r), len(x)))
        for j in range(len(x)):
            dx = np.zeros_like(x)
            dx[j] = steps[j] * max(1.0, abs(x[j]))
            jac[:, j] = (residuals(x + dx) - residuals(x - dx)) / (2 * dx[j])
        jtj, jtr = jac.T @ jac, jac.T @ r
        improved = False
        while lam < 1e12:
            step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), -jtr)
            r_new = residuals(x + step)
            if r_new @ r_new < r @ r:
                x, r, lam, improved = x + step, r_new, lam * 0.3, True
                break
            lam *= 10
        if not improved or np.max(np.abs(step)) < 1e-12:
            break
    cam, rigs = unpack(x)
    return IntrinsicsRefinement(cam, rigs, float(np.sqrt(np.mean(r**2) * 2)), rms_before, it)
