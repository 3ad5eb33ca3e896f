"""The facade through MeshLab's raster projection, for comparison with our bake (bench/bake.py --meshlab).

MeshLab keeps no distortion, so the thermal images are first undistorted through the exact
camera model to pinholes with the same fx, fy, cx, cy, and written as 8-bit PNGs (6..24 C mapped
to 0..255; MeshLab projects colours). A MeshLab project (.mlp) holds one VCGCamera per raster:
TranslationVector = -C, RotationMatrix = diag(1, -1, -1) R, FocalMm = f with PixelSizeMm 1.
pymeshlab's "Project active rasters color to current mesh, filling the texture" then fills the
OBJ's own UV layout. Needs Debian's xvfb, libgl1-mesa-dri, libglx-mesa0, libqt5gui5 and
pymeshlab 2025.7; this script re-runs itself under xvfb-run.

    .venv/bin/python bench/meshlab_project.py [--resolution 2048] [--views 42]
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)

T_MIN, T_MAX = 6.0, 24.0  # the facade spans 8..22 C; the margin keeps noise from clipping


def undistorted_8bit(camera, raw, slope, intercept):
    import cv2

    from thermal_twin.thermal_addon.camera.models import Camera

    fx, fy = camera.focal
    cx, cy = camera.principal_point
    pinhole = Camera("PINHOLE", camera.width, camera.height, (fx, fy, cx, cy))
    cols, rows = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    xy = np.column_stack([cols.ravel() + 0.5, rows.ravel() + 0.5])
    src = camera.img_from_normalized(pinhole.cam_from_img(xy)) - 0.5  # OpenCV pixel centres for remap
    t = raw.astype(np.float32) * slope + intercept
    out = cv2.remap(t, src[:, 0].reshape(t.shape).astype(np.float32), src[:, 1].reshape(t.shape).astype(np.float32),
                    cv2.INTER_LINEAR, borderValue=np.nan)
    grey = np.clip(np.rint((np.nan_to_num(out, nan=T_MIN) - T_MIN) / (T_MAX - T_MIN) * 255), 0, 255).astype(np.uint8)
    return np.dstack([grey, grey, grey]), pinhole


def write_project(path: Path, mesh: Path, rasters):
    lines = ['<!DOCTYPE MeshLabDocument>', '<MeshLabProject>', ' <MeshGroup>',
             f'  <MLMesh label="mesh" filename="{mesh}"><MLMatrix44>1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1 </MLMatrix44>'
             '</MLMesh>', ' </MeshGroup>', ' <RasterGroup>']
    for name, image, camera, pose in rasters:
        c = pose.centre
        r = np.diag([1.0, -1.0, -1.0]) @ pose.rotation
        rot = np.eye(4)
        rot[:3, :3] = r
        fx, fy = camera.focal
        cx, cy = camera.principal_point
        lines += [f'  <MLRaster label="{name}">',
                  f'   <VCGCamera TranslationVector="{-c[0]} {-c[1]} {-c[2]} 1" LensDistortion="0 0" '
                  f'ViewportPx="{camera.width} {camera.height}" PixelSizeMm="1 {fx / fy}" CenterPx="{cx} {cy}" '
                  f'FocalMm="{fx}" RotationMatrix="{" ".join(f"{v:.12g}" for v in rot.ravel())} " CameraType="0"/>',
                  f'   <Plane semantic="1" fileName="{image}"/>', '  </MLRaster>']
    lines += [' </RasterGroup>', '</MeshLabProject>']
    path.write_text("\n".join(lines) + "\n")


def run_meshlab(project: Path, resolution: int, out_dir: Path) -> dict:
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_project(str(project))
    n = ms.raster_number()
    t = time.perf_counter()
    ms.compute_color_and_texture_from_active_rasters_projection(textname="meshlab_texture.png", texsize=resolution,
                                                                 dorefill=False)
    seconds = time.perf_counter() - t
    ms.save_current_mesh(str(out_dir / "meshlab.obj"))
    return {"rasters": n, "seconds": seconds}


def evaluate(texture_png: Path, resolution: int) -> dict:
    import cv2

    from sample_scenes import kit
    from sample_scenes.facade import generate as facade

    img = cv2.imread(str(texture_png), cv2.IMREAD_UNCHANGED)
    grey = img[..., 0].astype(np.float64) if img.ndim == 3 else img.astype(np.float64)
    alpha = img[..., 3] if img.ndim == 3 and img.shape[2] == 4 else np.full(grey.shape, 255)
    t = grey[::-1] / 255 * (T_MAX - T_MIN) + T_MIN  # Blender row order, like the truth helpers
    charts = facade.charts()
    kit.pack_atlas(charts, 8, facade.TEXTURE)
    chart, s, tt, pts = kit.texel_positions(charts, resolution)
    on = chart >= 0
    names = np.array([c.component for c in charts])
    comp = np.where(on, names[np.maximum(chart, 0)], "")
    truth = np.full(chart.shape, np.nan)
    truth[on] = facade.temperature(pts[on], comp[on])
    interior = kit.interior_mask(charts, chart, s, tt, facade.INTERIOR_MARGIN_M)
    seen = on & (alpha[::-1] > 0) & (grey[::-1] > 0)
    err = t - truth
    in_range = (truth > T_MIN) & (truth < T_MAX)
    return {"mean_error_c": float(np.nanmean(err[seen & interior & in_range])),
            "median_abs_error_c": float(np.nanmedian(np.abs(err[seen & interior & in_range]))),
            "rmse_all_seen_c": float(np.sqrt(np.nanmean(err[seen & in_range] ** 2))),
            "rmse_interior_c": float(np.sqrt(np.nanmean(err[seen & interior & in_range] ** 2))),
            "texels_seen": int(seen.sum())}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--resolution", type=int, default=2048)
    parser.add_argument("--views", type=int, default=42)
    parser.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--work", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if not args.inner:
        if shutil.which("xvfb-run") is None:
            raise SystemExit("MeshLab needs xvfb: apt-get install xvfb libgl1-mesa-dri libglx-mesa0 libqt5gui5")
        env = dict(os.environ, QT_PLUGIN_PATH="/usr/lib/x86_64-linux-gnu/qt5/plugins", QT_QPA_PLATFORM="xcb")
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24 +extension GLX", sys.executable, __file__,
                            "--inner", "--work", tmp, "--resolution", str(args.resolution), "--views",
                            str(args.views)], env=env, check=True)
        return
    import cv2

    from sample_scenes.facade import generate as facade

    work = args.work
    facade_dir = ROOT / "sample_scenes" / "facade"
    shutil.copy(facade_dir / "mesh.obj", work / "mesh.obj")
    shutil.copy(facade_dir / "mesh.mtl", work / "mesh.mtl")
    rasters = []
    for name, rgb_pose in facade.rgb_poses()[: args.views]:
        raw = cv2.imread(str(facade_dir / "thermal" / f"{name}_T.png"), cv2.IMREAD_UNCHANGED)
        image, pinhole = undistorted_8bit(facade.THERMAL_CAMERA, raw, facade.SLOPE, facade.INTERCEPT)
        cv2.imwrite(str(work / f"{name}.png"), image)
        rasters.append((name, work / f"{name}.png", pinhole, facade.THERMAL_FROM_RGB @ rgb_pose))
    write_project(work / "facade.mlp", work / "mesh.obj", rasters)
    run = run_meshlab(work / "facade.mlp", args.resolution, work)
    texture = work / "meshlab_texture.png"
    scores = evaluate(texture, args.resolution)
    if os.environ.get("MESHLAB_KEEP"):
        shutil.copy(texture, os.environ["MESHLAB_KEEP"])
    print(f"  MeshLab raster projection      {run['seconds'] / run['rasters']:8.2f} s per view "
          f"({run['rasters']} rasters, {args.resolution}^2, undistorted 8-bit images)")
    print(f"  MeshLab RMSE vs truth          {scores['rmse_interior_c']:8.3f} C interior, "
          f"{scores['rmse_all_seen_c']:.3f} C all seen, median |error| {scores['median_abs_error_c']:.3f} C "
          f"({scores['texels_seen']} texels)")
    print(json.dumps({"meshlab": run, "scores": scores}))


if __name__ == "__main__":
    main()
