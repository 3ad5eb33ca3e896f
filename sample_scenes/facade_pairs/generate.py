"""The sample facade as a dual-sensor drone would shoot it: RGB + thermal pairs, no model, no rig.

    python -m sample_scenes.facade_pairs.generate [--out DIR] [--views 0,3,7]

The facade's geometry and 42 poses, each shot twice as a DJI dual camera does: `IMG_k_W.JPG`, a
textured colour render (OPENCV 1200x900, a ray per pixel), and `IMG_k_T.png`, the thermal image (OPENCV 640x512,
16-bit raw counts through the facade's line, 0.05 C noise) from the facade's rig (0.5 deg, 5.2 cm)
applied to the RGB pose. Both in one folder (`images/`), with no COLMAP model, no thermal camera and
no rig: what `thermal init` gets from a drone. The temperature is the facade's plus a surface
texture of +-0.5 C (real walls are not smooth in the infrared, and thermal features need it); the
RGB albedo is a value-noise texture. Truth: `truth.json` (rig, cameras, poses), and
`generate.temperature` / `charts` for `sample_scenes.reference.texel_truth`. Not committed (the
images are 30 MB): the tests and `make samples` write it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sample_scenes import kit
from sample_scenes.facade import generate as facade
from thermal_twin.thermal_addon.camera.models import Camera

HERE = Path(__file__).resolve().parent
SEED = 20261216
TEXTURE = 1024
INTERIOR_MARGIN_M = facade.INTERIOR_MARGIN_M
NOISE_C = facade.NOISE_C
SKY_RGB = 215.0
RGB_CAMERA = Camera("OPENCV", 1200, 900, (1000.0, 1000.0, 601.5, 448.0, -0.04, 0.015, 0.0003, -0.0002))
# a drone's uncooled core: moderate barrel distortion, principal point a few pixels off centre
THERMAL_CAMERA = Camera("OPENCV", 640, 512, (520.0, 521.0, 323.5, 254.0, -0.12, 0.05, 0.0006, -0.0004))
THERMAL_FROM_RGB = facade.THERMAL_FROM_RGB
RIG_Q, RIG_T = facade.RIG_Q, facade.RIG_T
THERMAL_TEXTURE_C = 0.5
charts = facade.charts


_TABLES: dict[int, np.ndarray] = {}


def _lattice_noise(points: np.ndarray, cell: float, seed: int) -> np.ndarray:
    """Value noise in [-1, 1]: random values on a cubic lattice of `cell` metres, smoothly
    interpolated (hand-written: a few lines, and the generator must not depend on a noise package)."""
    if seed not in _TABLES:
        _TABLES[seed] = np.random.default_rng(seed).uniform(-1.0, 1.0, 1 << 16)
    table = _TABLES[seed]
    g = points / cell
    base = np.floor(g)
    f = g - base
    f = f * f * (3.0 - 2.0 * f)
    base = base.astype(np.int64)
    hx = (base[:, 0] * 73856093, (base[:, 0] + 1) * 73856093)
    hy = (base[:, 1] * 19349663, (base[:, 1] + 1) * 19349663)
    hz = (base[:, 2] * 83492791, (base[:, 2] + 1) * 83492791)
    wx, wy, wz = (1.0 - f[:, 0], f[:, 0]), (1.0 - f[:, 1], f[:, 1]), (1.0 - f[:, 2], f[:, 2])
    out = np.zeros(len(points))
    for a in (0, 1):
        for b in (0, 1):
            hxy, wxy = hx[a] ^ hy[b], wx[a] * wy[b]
            for c in (0, 1):
                out += wxy * wz[c] * table[(hxy ^ hz[c]) & 0xFFFF]
    return out


def thermal_texture(points: np.ndarray) -> np.ndarray:
    return THERMAL_TEXTURE_C * (0.6 * _lattice_noise(points, 0.35, SEED) + 0.4 * _lattice_noise(points, 0.15, SEED + 1))


def temperature(points: np.ndarray, components: np.ndarray) -> np.ndarray:
    return facade.temperature(points, components) + thermal_texture(points)


_ALBEDO = {"wall": (170, 150, 130), "glass": (70, 90, 110), "reveal": (200, 200, 195), "door": (120, 70, 40),
           "balcony": (160, 160, 160), "soffit": (190, 185, 175), "roof": (140, 60, 50), "ground": (110, 120, 90)}


def albedo(points: np.ndarray, components: np.ndarray) -> np.ndarray:
    """(n, 3) RGB: a colour per component modulated by three octaves of value noise."""
    base = np.array([_ALBEDO.get(c, (150, 150, 150)) for c in components], dtype=np.float64)
    n = (0.5 * _lattice_noise(points, 0.2, SEED + 2) + 0.3 * _lattice_noise(points, 0.08, SEED + 3)
         + 0.2 * _lattice_noise(points, 0.035, SEED + 4))
    return np.clip(base * (1.0 + 0.45 * n)[:, None], 0, 255)


def render_rgb(renderer: kit.Renderer, pose) -> np.ndarray:
    """(H, W, 3) uint8 render of the albedo, one ray per pixel centre (the texture's finest cell spans
    3 pixels or more at the survey's distances, so it does not alias)."""
    world_from_cam = pose.inverse()
    dirs = renderer.camera_rays(RGB_CAMERA, 0.5, 0.5) @ world_from_cam.rotation.T
    hit, loc, face = renderer.cast(np.repeat(world_from_cam.translation[None], len(dirs), 0), dirs)
    values = np.tile(SKY_RGB - 10.0 * np.arange(3), (len(dirs), 1))
    values[hit] = albedo(loc[hit], renderer.face_component[face[hit]])
    return np.clip(np.rint(values), 0, 255).astype(np.uint8).reshape(RGB_CAMERA.height, RGB_CAMERA.width, 3)


def generate(out: Path, views=None):
    import cv2

    images = out / "images"
    images.mkdir(parents=True, exist_ok=True)
    cs = charts()
    kit.pack_atlas(cs, 4, TEXTURE)
    renderer = kit.Renderer(cs, temperature, facade.SKY_C)
    poses = facade.rgb_poses()
    for i, (name, rgb_from_world) in enumerate(poses):
        if views is not None and i not in views:
            continue
        colour = render_rgb(renderer, rgb_from_world)
        cv2.imwrite(str(images / f"{name}_W.JPG"), colour[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
        t = renderer.render(THERMAL_CAMERA, THERMAL_FROM_RGB @ rgb_from_world)
        t = t + np.random.default_rng(SEED + i).normal(0.0, NOISE_C, t.shape)
        kit.write_png16(images / f"{name}_T.png", facade.raw_counts(t), compression=1)  # not committed
    kit.dump_json(out / "truth.json", {
        "radiometric_line": {"slope": facade.SLOPE, "intercept": facade.INTERCEPT},
        "noise_sigma_c": NOISE_C,
        "rig": {"rotation_wxyz": list(RIG_Q), "translation": list(RIG_T)},
        "rgb_camera": {"model": RGB_CAMERA.model, "width": RGB_CAMERA.width, "height": RGB_CAMERA.height,
                       "params": list(RGB_CAMERA.params)},
        "thermal_camera": {"model": THERMAL_CAMERA.model, "width": THERMAL_CAMERA.width,
                           "height": THERMAL_CAMERA.height, "params": list(THERMAL_CAMERA.params)},
        "rgb_from_world": {name: {"rotation": pose.rotation.tolist(), "translation": pose.translation.tolist()}
                           for name, pose in poses},
        "texture": {"resolution": TEXTURE, "interior_margin_m": INTERIOR_MARGIN_M},
    })


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE)
    parser.add_argument("--views", help="comma-separated view indices to render (default: all)")
    args = parser.parse_args(argv)
    views = None if args.views is None else {int(v) for v in args.views.split(",") if v}
    generate(args.out, views)


if __name__ == "__main__":
    main()
