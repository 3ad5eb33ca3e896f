"""A dense surface (DSM) of the real DJI survey from its thermal frames, checked against the sparse
points it did not use, then judged on held-out views (README, "From `thermal init` alone").

    .venv/bin/python bench/dsm.py MODEL OUT [--cell-factor 1] [--min-pairs 2]
    .venv/bin/python -m thermal_addon init IMAGES --colmap MODEL --mesh OUT/dsm.obj --out OUT/survey
    .venv/bin/python -m thermal_addon validate OUT/survey/survey.toml --out OUT/survey/twin

MODEL is init's own structure from motion (`thermal init IMAGES` writes reconstruction/sparse/0).
The check: a tenth of the reliable sparse points (seeded) is held out; the sparse terrain of the
other nine tenths is the DSM's prior, and both are measured by the distance along the plane's
normal from each held-out point to the surface (median and 90th percentile, in units and in
ground sampling distances). Then the DSM of all the points' terrain goes to OUT/dsm.obj, with
OUT/dsm.png: its shaded relief beside the cells' consistency count (black: the prior's).
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

from demo_real import DATA  # noqa: E402

import extension_package  # noqa: E402,F401  (the library as thermal_twin.thermal_addon)


def relief(height, cell):
    """An 8-bit shaded relief (light from the north-west) of a heightfield, NaN black."""
    gy, gx = np.gradient(np.nan_to_num(height, nan=float(np.nanmedian(height))), cell)
    shade = (-gx - gy) / np.sqrt(2) / np.sqrt(1 + gx * gx + gy * gy)
    out = np.clip(128 + 127 * shade * 2, 0, 255).astype(np.uint8)
    out[~np.isfinite(height)] = 0
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--images", type=Path, default=DATA / "images")
    parser.add_argument("--cell-factor", type=float, default=1.0, help="cell side in ground sampling distances")
    parser.add_argument("--min-pairs", type=int, default=2)
    parser.add_argument("--neighbours", type=int, default=3)
    args = parser.parse_args()
    import cv2

    from thermal_twin.thermal_addon.geo import dsm
    from thermal_twin.thermal_addon.geo.terrain import reliable_points, terrain_mesh
    from thermal_twin.thermal_addon.io.colmap import read_model

    args.out.mkdir(parents=True, exist_ok=True)
    model = read_model(args.model)
    pictures = dsm.model_pictures(model, args.images, print)
    centres = np.array([im.cam_from_world.centre for im in model.images.values()])
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    rng = np.random.default_rng(0)
    held = rng.random(len(points)) < 0.1
    v90, f90, _ = terrain_mesh(points[~held], viewer=centres.mean(axis=0))
    opts = dict(cell_factor=args.cell_factor, min_pairs=args.min_pairs, neighbours=args.neighbours)
    t = time.perf_counter()
    check = dsm.dense_surface(model, pictures, terrain=(v90, f90), progress=print, **opts)
    print(f"dense surface: {time.perf_counter() - t:.1f} s")
    surface, z = check.height_at(points[held])
    prior, _ = check.height_at(points[held], check.prior)
    gsd = check.cell / args.cell_factor
    print(f"{held.sum()} held-out sparse points; distance along the normal (units / GSDs):")
    for label, s in (("sparse terrain of the other 90 %", prior), ("DSM over it", surface)):
        e = np.abs(s - z)
        e = e[np.isfinite(e)]
        print(f"  {label:34s} median {np.median(e):.4f} / {np.median(e) / gsd:.2f}  p90 {np.percentile(e, 90):.4f} / "
              f"{np.percentile(e, 90) / gsd:.2f}  mean {e.mean():.4f}  ({len(e)} points)")
    _, full = dsm.dsm_from_model(args.model, args.images, args.out / "dsm.obj", progress=print, **opts)
    count = np.clip(np.nan_to_num(full.count * 255.0 / max(1, np.nanpercentile(full.count, 99))), 0, 255)
    count[~full.used] = 0
    cv2.imwrite(str(args.out / "dsm.png"), np.hstack([relief(full.height, full.cell), count.astype(np.uint8)])[::-1])
    print(f"{np.isfinite(full.height).sum()} vertices: {args.out / 'dsm.obj'}; {args.out / 'dsm.png'}")


if __name__ == "__main__":
    main()
