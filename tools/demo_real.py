"""The real DJI survey (../shared/datasets/dji_m2ea_nadir): terrain, survey, `thermal validate`.

    .venv/bin/python tools/demo_real.py [--out out/dji_real] [--resolution 1024] [--holdout 8]
                                        [--harmonise none|offset|smooth|shading]

1. A 2.5D terrain mesh from the COLMAP points (thermal_addon/geo/terrain.py).
2. A survey.toml (pairing = "colmap": the thermal images are the COLMAP images; values in degrees
   C through dji-thermal-cli).
3. `thermal validate`: the twin of all views, and each held-out view predicted by the twin of the
   others (out/dji_real/twin/validation.json, report.html's Validation section).
4. `thermal ortho`: the twin georeferenced from the images' GPS ([georeference] gps = "exif", the
   UTM zone picked from it) as a temperature orthomosaic (out/dji_real/ortho/ortho.tif, a COG).

With --init it runs what a new user runs instead: `thermal init IMAGES` (its own structure from
motion, no COLMAP model given) and `thermal validate` of the survey init wrote, with init's
defaults (out/dji_real_init/).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)

sys.path.insert(0, str(ROOT / "tools"))
from datasets import data_root  # noqa: E402  ($THERMAL_TWIN_DATA, ../shared/datasets or .datasets: make datasets)

DATA = data_root() / "dji_m2ea_nadir"

SURVEY = """name = "DJI M2EA nadir survey (real)"

[reconstruction]
colmap = "{colmap}"
mesh = "terrain.obj"

[thermal]
images = "{images}"
pairing = "colmap"
format = "dji_rjpeg"
values = "celsius"
harmonise = "{harmonise}"

[bake]
resolution = {resolution}
fusion = "median"
max_incidence_deg = 70
min_views = 1
edge_margin_px = 2

[georeference]
crs = "auto-utm"
gps = "exif"
"""


def make_terrain(out: Path):
    from thermal_twin.thermal_addon.geo.terrain import reliable_points, terrain_mesh, write_obj
    from thermal_twin.thermal_addon.io.colmap import read_model

    model = read_model(DATA / "colmap_sparse")
    centres = np.array([im.cam_from_world.centre for im in model.images.values()])
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    vertices, faces, uv = terrain_mesh(points, viewer=centres.mean(axis=0))
    write_obj(out / "terrain.obj", vertices, faces, uv)
    return len(vertices), len(faces)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="default: out/dji_real (out/dji_real_init with --init)")
    parser.add_argument("--init", action="store_true", help="thermal init on the images alone, then validate with "
                        "init's defaults (the other options do not apply)")
    parser.add_argument("--resolution", type=int, default=1024)
    parser.add_argument("--holdout", type=int, default=8, help="views held out, spread over the flight")
    parser.add_argument("--engine", choices=("cameralight", "projection"), default="projection")
    parser.add_argument("--harmonise", choices=("none", "offset", "smooth", "shading"), default="shading",
                        help="per-view offsets (and with shading, their variation across the frame) against the "
                             "other views, drifting in capture time, which predicts each held-out view's "
                             "(uncooled sensors drift)")
    parser.add_argument("--gsd", type=float, help="orthomosaic ground sample distance, metres (default: the views' "
                        "own)")
    args = parser.parse_args()
    from thermal_twin.thermal_addon.app.cli import main as cli

    out = (args.out or ROOT / "out" / ("dji_real_init" if args.init else "dji_real")).resolve()
    if args.init:
        code = cli(["init", str(DATA / "images"), "--out", str(out), "--force"])
        if code == 0:
            code = cli(["validate", str(out / "survey.toml"), "--out", str(out / "twin"), "--holdout",
                        str(args.holdout)])
        raise SystemExit(code)
    out.mkdir(parents=True, exist_ok=True)
    nv, nf = make_terrain(out)
    print(f"terrain: {nv} vertices, {nf} faces from the COLMAP points")
    survey_path = out / "survey.toml"
    survey_path.write_text(SURVEY.format(colmap=DATA / "colmap_sparse", images=DATA / "images",
                                         resolution=args.resolution, harmonise=args.harmonise))
    code = cli(["validate", str(survey_path), "--out", str(out / "twin"), "--holdout", str(args.holdout),
                "--engine", args.engine])
    if code == 0:
        gsd = ["--gsd", str(args.gsd)] if args.gsd else []
        code = cli(["ortho", str(out / "twin"), *gsd, "--out", str(out / "ortho" / "ortho.tif")])
    raise SystemExit(code)


if __name__ == "__main__":
    main()
