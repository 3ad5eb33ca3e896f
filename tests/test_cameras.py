"""Camera models against pycolmap, OpenCV and values computed by hand."""

import cv2
import numpy as np
import pycolmap
import pytest

from thermal_twin.thermal_addon.bake.projection import COMPILED_MODELS, compiled_model
from thermal_twin.thermal_addon.base.compiled import compiled_kernels
from thermal_twin.thermal_addon.base.conventions import opencv_from_colmap_pixels
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.camera.models import MODELS, Camera

W, H = 640, 512
# Realistic parameters per model: distortion strong enough to matter, invertible over the whole image.
EXTRA = {
    "SIMPLE_RADIAL": [-0.1],
    "RADIAL": [-0.1, 0.02],
    "OPENCV": [-0.2, 0.05, 0.001, -0.002],
    "OPENCV_FISHEYE": [0.05, -0.01, 0.002, -0.001],
    "FULL_OPENCV": [-0.35, 0.12, 0.0012, -0.0009, 0.01, 0.01, 0.002, 0.0005],
    "FOV": [0.9],
    "SIMPLE_RADIAL_FISHEYE": [0.05],
    "RADIAL_FISHEYE": [0.05, -0.01],
    "THIN_PRISM_FISHEYE": [0.05, -0.01, 0.001, -0.001, 0.002, -0.001, 0.001, -0.0005],
    "RAD_TAN_THIN_PRISM_FISHEYE": [0.05, -0.01, 0.002, -0.001, 0.0005, -0.0001, 0.001, -0.001, 0.0005, 0.0002,
                                   -0.0003, 0.0001],
    "SIMPLE_DIVISION": [-0.1],
    "DIVISION": [-0.1],
    "EUCM": [0.6, 1.1],
}


def params_for(name):
    spec = MODELS[name]
    base = {1: [400.0, 329.0, 247.5], 2: [400.0, 410.0, 329.0, 247.5], 0: [W, H]}[spec.num_focal]
    return base + EXTRA.get(name, [])


def image_pixels(rng, n=3000):
    xy = np.column_stack([rng.uniform(0, W, n), rng.uniform(0, H, n)])
    corners = [[0, 0], [W, 0], [0, H], [W, H], [0.5, 0.5], [W - 0.5, H - 0.5]]
    return np.vstack([xy, corners])


def test_every_pycolmap_model_is_known():
    names = {n for n in pycolmap.CameraModelId.__members__ if n != "INVALID"}
    assert names == set(MODELS)
    for name in names:
        ref = pycolmap.Camera(model=name, width=W, height=H, params=params_for(name))
        assert tuple(s.strip() for s in ref.params_info.split(",")) == MODELS[name].params_info
        assert int(pycolmap.CameraModelId.__members__[name].value) == MODELS[name].model_id


@pytest.mark.parametrize("name", sorted(set(MODELS) - {"EQUIRECTANGULAR"}))
def test_every_model_round_trips_over_the_whole_image(name):
    """Camera runs pycolmap's own models (camera/models.py); what is ours is the glue: the pixel
    -> ray -> pixel round trip over the image, corners included, and 3D points at random depths."""
    rng = np.random.default_rng(7)
    ours = Camera(name, W, H, params_for(name))
    xy = image_pixels(rng)
    norm = ours.cam_from_img(xy)
    assert np.isfinite(norm).all()
    assert np.max(np.abs(ours.img_from_normalized(norm) - xy)) <= 1e-6
    depth = rng.uniform(0.3, 50.0, (len(xy), 1))
    assert np.max(np.abs(ours.img_from_cam(np.hstack([norm, np.ones((len(xy), 1))]) * depth) - xy)) <= 1e-6
    rays = ours.ray_from_img(xy)
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0) and np.max(np.abs(ours.img_from_cam(rays) - xy)) <= 1e-6


def test_a_pixel_no_ray_reaches_is_nan():
    """With k1 = -0.3 alone the distorted radius r - 0.3 r^3 peaks at r = 1/sqrt(0.9): no ray lands
    farther than (2/3)/sqrt(0.9) = 0.7027 focal lengths (351.4 px at f = 500) from the centre."""
    cam = Camera("OPENCV", W, H, [500.0, 500.0, 320.0, 256.0, -0.3, 0.0, 0.0, 0.0])
    peak = 500.0 * (2.0 / 3.0) / np.sqrt(0.9)
    xy = np.array([[320.0 + peak - 1.0, 256.0], [320.0, 256.0 - peak + 1.0], [320.0 + peak + 1.0, 256.0],
                   [320.0, 256.0 + peak + 1.0]])
    norm = cam.cam_from_img(xy)
    assert np.isfinite(norm[:2]).all() and np.isnan(norm[2:]).all()
    assert np.max(np.abs(cam.img_from_normalized(norm[:2]) - xy[:2])) <= 1e-6


def test_parity_equirectangular_rays():
    rng = np.random.default_rng(3)
    ours = Camera("EQUIRECTANGULAR", W, H, [W, H])
    ref = pycolmap.Camera(model="EQUIRECTANGULAR", width=W, height=H, params=[W, H])
    rays = rng.normal(size=(2000, 3))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    px = ours.img_from_cam(rays)
    assert np.max(np.abs(px - np.asarray(ref.img_from_cam(rays)))) <= 1e-6
    assert np.max(np.abs(ours.ray_from_img(px) - rays)) <= 1e-12


def test_behind_camera_is_nan():
    cam = Camera("FULL_OPENCV", W, H, params_for("FULL_OPENCV"))
    out = cam.img_from_cam([[0.1, 0.2, -1.0], [0.0, 0.0, 0.0], [0.1, 0.1, 1.0]])
    assert np.isnan(out[:2]).all() and np.isfinite(out[2]).all()


@pytest.mark.parametrize("name", ["OPENCV", "FULL_OPENCV"])
def test_parity_with_cv2_project_points(name):
    rng = np.random.default_rng(11)
    params = params_for(name)
    cam = Camera(name, W, H, params)
    points = np.column_stack([rng.uniform(-2, 2, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(3, 8, 500)])
    fx, fy, cx, cy = params[:4]
    k = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    dist = np.array(params[4:], dtype=np.float64)  # OpenCV's (k1, k2, p1, p2[, k3, k4, k5, k6]) order
    ref, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), k, dist)
    # Same K in both conventions means OpenCV's pixel equals ours as a number; the half-pixel
    # shift applies when one camera is expressed in the other's convention (checked below).
    assert np.max(np.abs(cam.img_from_cam(points) - ref.reshape(-1, 2))) <= 1e-9
    k_cv = k.copy()
    k_cv[0, 2] -= 0.5
    k_cv[1, 2] -= 0.5
    ref_cv, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), k_cv, dist)
    assert np.max(np.abs(opencv_from_colmap_pixels(cam.img_from_cam(points)) - ref_cv.reshape(-1, 2))) <= 1e-9


def test_parity_with_cv2_fisheye():
    rng = np.random.default_rng(5)
    params = params_for("OPENCV_FISHEYE")
    cam = Camera("OPENCV_FISHEYE", W, H, params)
    points = np.column_stack([rng.uniform(-3, 3, 500), rng.uniform(-3, 3, 500), rng.uniform(0.5, 4, 500)])
    fx, fy, cx, cy = params[:4]
    k = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1.0]])
    ref, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, np.array(params[4:]))
    assert np.max(np.abs(opencv_from_colmap_pixels(cam.img_from_cam(points)) - ref.reshape(-1, 2))) <= 1e-9


def test_cv2_undistort_points_matches_inverse():
    params = params_for("FULL_OPENCV")
    cam = Camera("FULL_OPENCV", W, H, params)
    rng = np.random.default_rng(2)
    xy = image_pixels(rng, 400)
    fx, fy, cx, cy = params[:4]
    k = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1.0]])
    ref = cv2.undistortPointsIter(
        opencv_from_colmap_pixels(xy).reshape(-1, 1, 2), k, np.array(params[4:]), None, None,
        (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14),
    ).reshape(-1, 2)
    assert np.max(np.abs(cam.cam_from_img(xy) - ref)) * fx <= 1e-6


def test_simple_radial_by_hand():
    # f=100, c=(50, 40), k=0.1; the point (1, 2, 4) has u=0.25, v=0.5, r2=0.3125, factor 1.03125
    cam = Camera("SIMPLE_RADIAL", 100, 80, [100.0, 50.0, 40.0, 0.1])
    assert np.allclose(cam.img_from_cam([[1.0, 2.0, 4.0]]), [[50 + 100 * 0.25 * 1.03125, 40 + 100 * 0.5 * 1.03125]])


def test_pixel_centre_convention_by_hand():
    # A pinhole with its principal point at the image centre sees the optical axis at (W/2, H/2),
    # which is the corner between the four middle pixels: COLMAP pixel centres sit at +0.5.
    cam = Camera("PINHOLE", 4, 2, [10.0, 10.0, 2.0, 1.0])
    assert np.allclose(cam.img_from_cam([[0, 0, 1.0]]), [[2.0, 1.0]])
    assert np.allclose(opencv_from_colmap_pixels(cam.img_from_cam([[0, 0, 1.0]])), [[1.5, 0.5]])
    # the centre of the top-left pixel, (0.5, 0.5), is the ray ((0.5 - 2) / 10, (0.5 - 1) / 10, 1)
    assert np.allclose(cam.cam_from_img([[0.5, 0.5]]), [[-0.15, -0.05]])


def test_bad_parameters_are_input_errors():
    with pytest.raises(InputError, match="FULL_OPENCV takes 12 parameters"):
        Camera("FULL_OPENCV", W, H, [1, 2, 3])
    with pytest.raises(InputError, match="unknown camera model"):
        Camera("BROWN", W, H, [1, 2, 3])
    with pytest.raises(InputError, match="positive"):
        Camera("PINHOLE", 0, H, [1, 1, 1, 1])


@pytest.mark.parametrize("name", sorted(COMPILED_MODELS))
def test_compiled_models_match_pycolmap(name):
    """The models the projection engine's loop applies itself (kernels.project_pass) are COLMAP's:
    pycolmap's pixels to 1e-8 px for points covering the frame, beyond it (to 60 deg off the axis),
    on the axis itself and behind the camera (NaN)."""
    kernels = compiled_kernels()
    assert kernels is not None, "numba is a requirement (requirements.txt, the extension's wheels)"
    rng = np.random.default_rng(11)
    params = params_for(name)
    ref = pycolmap.Camera(model=name, width=W, height=H, params=params)
    in_frame = np.hstack([np.asarray(ref.cam_from_img(image_pixels(rng))), np.ones((3006, 1))])
    theta, phi = np.radians(rng.uniform(0.0, 60.0, 3000)), rng.uniform(0.0, 2 * np.pi, 3000)
    wide = np.column_stack([np.tan(theta) * np.cos(phi), np.tan(theta) * np.sin(phi), np.ones(3000)])
    axis = np.array([[0.0, 0.0, 1.0], [1e-17, -1e-17, 1.0], [1e-9, 2e-9, 1.0]])
    points = np.vstack([in_frame, wide, axis]) * rng.uniform(0.3, 50.0, (len(in_frame) + 3003, 1))
    out = np.empty((len(points), 2))
    kernels.pixels_pass(*compiled_model(Camera(name, W, H, params)), points, out)
    assert np.max(np.abs(out - np.asarray(ref.img_from_cam(points)))) <= 1e-8
    behind = np.empty((2, 2))
    kernels.pixels_pass(*compiled_model(Camera(name, W, H, params)), np.array([[0.1, 0.2, -1.0], [0, 0, 0.0]]),
                        behind)
    assert np.isnan(behind).all()
