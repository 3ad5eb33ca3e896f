"""Heated-chessboard calibration images through a known camera (deterministic, 16-bit counts).

    python -m sample_scenes.calibration.generate --out DIR [--variant full_opencv|fisheye]

20 views of a 9x6 (inner corners) chessboard with 5 cm squares, hot squares 40 C on a 20 C board,
rendered with 4x4 rays per pixel through the exact camera model, Gaussian blur (sigma 0.8 px,
the optics) and noise (0.05 C), as raw counts temperature_c = 0.01 * raw - 100. truth.json holds
the camera. Images are not committed: tests make them in a second.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sample_scenes import kit
from thermal_twin.thermal_addon.camera.models import Camera

SIZE = (9, 6)
SQUARE = 0.05
VARIANTS = {
    "full_opencv": Camera("FULL_OPENCV", 640, 512, (500.0, 501.5, 329.0, 247.5, -0.35, 0.12, 0.0012, -0.0009,
                                                     0.01, 0.01, 0.002, 0.0005)),
    "fisheye": Camera("OPENCV_FISHEYE", 640, 512, (260.0, 260.8, 322.4, 258.9, 0.05, -0.01, 0.003, -0.001)),
}
HOT_C, COLD_C, NOISE_C = 40.0, 20.0, 0.05


def board_value(x, y):
    """Temperature on the board plane (board frame, metres): chessboard with a one-square margin."""
    i, j = np.floor(x / SQUARE), np.floor(y / SQUARE)
    on_squares = (i >= -1) & (i <= SIZE[0] - 1) & (j >= -1) & (j <= SIZE[1] - 1)
    checker = ((i + j) % 2 == 0)
    return np.where(on_squares & checker, COLD_C, HOT_C)


def poses(camera: Camera, n: int, rng):
    centre = np.array([(SIZE[0] - 1) * SQUARE / 2, (SIZE[1] - 1) * SQUARE / 2, 0.0])
    corners = np.array([[-SQUARE, -SQUARE, 0], [SIZE[0] * SQUARE, -SQUARE, 0], [-SQUARE, SIZE[1] * SQUARE, 0],
                        [SIZE[0] * SQUARE, SIZE[1] * SQUARE, 0]], float)
    out = []
    while len(out) < n:
        tilt = np.radians(rng.uniform(0, 35))
        azimuth = rng.uniform(0, 2 * np.pi)
        distance = rng.uniform(0.45, 0.8) * camera.focal[0] / 500.0
        direction = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)])
        eye = centre + direction * distance
        aim = centre + np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15), 0.0])
        roll_up = np.array([np.cos(rng.uniform(-0.4, 0.4)), np.sin(rng.uniform(-0.4, 0.4)), 0.0])
        pose = kit.look_at(eye, aim, up=roll_up)
        px = camera.img_from_cam(pose.apply(corners))
        margin = 8
        if np.all(np.isfinite(px)) and np.all((px[:, 0] > margin) & (px[:, 0] < camera.width - margin)
                                              & (px[:, 1] > margin) & (px[:, 1] < camera.height - margin)):
            out.append(pose)
    return out


def subpixel_rays(camera: Camera, supersample=4):
    """Camera-frame rays of supersample^2 positions in every pixel (the same for every view)."""
    h, w = camera.height, camera.width
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    offsets = (np.arange(supersample) + 0.5) / supersample
    return [camera.ray_from_img(np.column_stack([cols.ravel() + dx, rows.ravel() + dy]))
            for dy in offsets for dx in offsets]


def render(camera: Camera, pose, rng, rays_list):
    import cv2

    h, w = camera.height, camera.width
    world_from_cam = pose.inverse()
    acc = np.zeros(h * w)
    o = world_from_cam.translation
    for rays in rays_list:
        d = rays @ world_from_cam.rotation.T
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -o[2] / d[:, 2]
        hit = np.isfinite(s) & (s > 0)
        p = o + s[:, None] * d
        acc += np.where(hit, board_value(p[:, 0], p[:, 1]), HOT_C)
    image = (acc / len(rays_list)).reshape(h, w)
    image = cv2.GaussianBlur(image, (0, 0), 0.8)
    image += rng.normal(0, NOISE_C, image.shape)
    return np.clip(np.rint((image + 100.0) / 0.01), 0, 65535).astype(np.uint16)


def generate(out: Path, variant: str, views: int = 20, seed: int = 11):
    camera = VARIANTS[variant]
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True, exist_ok=True)
    rays = subpixel_rays(camera)
    for i, pose in enumerate(poses(camera, views, rng)):
        kit.write_png16(out / f"board_{i:02d}.png", render(camera, pose, rng, rays), compression=1)  # not committed
    (out / "truth.json").write_text(json.dumps({"model": camera.model, "width": camera.width, "height": camera.height,
                                                "params": list(camera.params), "pattern": "chessboard",
                                                "size": list(SIZE), "square_m": SQUARE}, indent=2) + "\n")
    return camera


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--variant", choices=sorted(VARIANTS), default="full_opencv")
    args = parser.parse_args(argv)
    generate(args.out, args.variant)


if __name__ == "__main__":
    main()
