"""Generate the tiny sample surveys: a 1 m cube on a plane, 8 thermal views, values in degrees C.

    python -m sample_scenes.tiny.generate [--out DIR]

Two camera variants (pinhole/, fisheye/), each with:
- thermal/*.exr: temperature at each pixel centre (one ray per pixel, no noise);
- pixel_id/*.exr: every pixel's value is its own index row * width + col, so a baker with
  nearest-pixel lookup must return, per texel, the index of the pixel its centre projects to;
- survey.toml (temperatures) and survey_pixel_id.toml (pixel IDs, nearest lookup).
The thermal images are the COLMAP images (pairing = "colmap").
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sample_scenes import kit
from thermal_twin.thermal_addon.camera.models import Camera

HERE = Path(__file__).resolve().parent
SEED = 7
TEXTURE = 256
SKY_C = -20.0
VARIANTS = {
    "pinhole": Camera("PINHOLE", 160, 128, (140.0, 141.0, 81.3, 63.2)),
    "fisheye": Camera("OPENCV_FISHEYE", 160, 128, (75.0, 75.5, 80.6, 64.4, 0.03, -0.01, 0.002, -0.0005)),
}


def charts() -> list[kit.Chart]:
    return [
        kit.quad("cube_top", "cube", (-0.5, -0.5, 1.0), (1, 0, 0), (0, 1, 0)),
        kit.quad("cube_front", "cube", (-0.5, -0.5, 0.0), (1, 0, 0), (0, 0, 1)),
        kit.quad("cube_back", "cube", (0.5, 0.5, 0.0), (-1, 0, 0), (0, 0, 1)),
        kit.quad("cube_left", "cube", (-0.5, 0.5, 0.0), (0, -1, 0), (0, 0, 1)),
        kit.quad("cube_right", "cube", (0.5, -0.5, 0.0), (0, 1, 0), (0, 0, 1)),
        kit.quad("ground", "ground", (-2, -2, 0), (4, 0, 0), (0, 4, 0),
                 kit.wall_cells(4.0, 4.0, [(1.5, 2.5, 1.5, 2.5)])),
    ]


def temperature(points, components):
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return np.where(components == "cube", 20.0 + 3.0 * x - 2.0 * y + 4.0 * z, 10.0 + x + 0.5 * y)


def poses():
    out = []
    for i in range(8):
        a = 2 * np.pi * i / 8 + 0.2
        h = 1.5 if i % 2 else 2.8
        out.append((f"view_{i:02d}", kit.look_at((3.5 * np.cos(a), 3.5 * np.sin(a), h), (0.0, 0.0, 0.4))))
    return out


SURVEY = """name = "Tiny {variant} ({what})"

[reconstruction]
colmap = "colmap/sparse/0"
mesh = "mesh.obj"

[thermal]
images = "{images}"
pairing = "colmap"
format = "exr"
values = "celsius"

[bake]
resolution = {res}
fusion = "mean"
max_incidence_deg = 89
lookup = "{lookup}"
edge_margin_px = {edge}
"""


def render_pixel_centres(renderer, camera, pose):
    h, w = camera.height, camera.width
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    xy = np.column_stack([cols.ravel() + 0.5, rows.ravel() + 0.5])
    world_from_cam = pose.inverse()
    dirs = camera.ray_from_img(xy) @ world_from_cam.rotation.T
    hit, loc, face = renderer.cast(np.repeat(world_from_cam.translation[None], len(xy), 0), dirs)
    values = np.full(len(xy), SKY_C)
    values[hit] = temperature(loc[hit], renderer.face_component[face[hit]])
    return values.reshape(h, w)


def generate_variant(out: Path, camera: Camera, variant: str):
    rng = np.random.default_rng(SEED)
    out.mkdir(parents=True, exist_ok=True)
    cs = charts()
    kit.pack_atlas(cs, gutter_texels=4, resolution=TEXTURE)
    kit.write_obj(out / "mesh.obj", cs)
    renderer = kit.Renderer(cs, temperature, SKY_C)
    views = poses()
    pts, comps = kit.surface_samples(cs, 40.0, rng)
    vis = np.stack([renderer.visible(pts, pose.centre) for _, pose in views], axis=1)
    for ii, (_, pose) in enumerate(views):
        px = camera.img_from_cam(pose.apply(pts))
        vis[:, ii] &= np.all(np.isfinite(px), axis=1) & (px[:, 0] >= 0) & (px[:, 0] < camera.width) & (
            px[:, 1] >= 0) & (px[:, 1] < camera.height)
    grey = np.clip(40 + 6 * temperature(pts, comps), 0, 255).astype(np.uint8)
    kit.write_colmap(out / "colmap" / "sparse" / "0", camera, [(n + ".png", p) for n, p in views], pts,
                     np.stack([grey] * 3, axis=1), [list(np.flatnonzero(v)) for v in vis])
    ids = np.arange(camera.width * camera.height, dtype=np.float32).reshape(camera.height, camera.width)
    for folder in ("thermal", "pixel_id"):
        (out / folder).mkdir(exist_ok=True)
    for name, pose in views:
        kit.write_exr(out / "thermal" / f"{name}.exr", render_pixel_centres(renderer, camera, pose))
        kit.write_exr(out / "pixel_id" / f"{name}.exr", ids)
    (out / "survey.toml").write_text(SURVEY.format(variant=variant, what="temperatures", images="thermal",
                                                   res=TEXTURE, lookup="linear", edge=1.0))
    (out / "survey_pixel_id.toml").write_text(SURVEY.format(variant=variant, what="pixel IDs", images="pixel_id",
                                                            res=TEXTURE, lookup="nearest", edge=0.0))
    kit.dump_json(out / "truth.json", {
        "camera": {"model": camera.model, "width": camera.width, "height": camera.height,
                   "params": list(camera.params)},
        "temperature": {"cube": "20 + 3 x - 2 y + 4 z", "ground": "10 + x + 0.5 y", "sky_c": SKY_C},
        "pixel_id": "value = row * width + col (row 0 at the top of the file)",
        "texture_resolution": TEXTURE,
        "views": [n for n, _ in views],
    })


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE)
    args = parser.parse_args(argv)
    for variant, camera in VARIANTS.items():
        generate_variant(args.out / variant, camera, variant)


if __name__ == "__main__":
    main()
