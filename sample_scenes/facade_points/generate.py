"""The sample facade as a point cloud, with the facade's own thermal survey (deterministic).

    python -m sample_scenes.facade_points.generate [--out DIR] [--spacing 0.01]

The surface of the facade mesh sampled on a regular grid: `spacing` (1 cm) on the wall, its
openings and the balcony, four times that on the ground and the roof; no normals (as most
scanners and photogrammetry clouds), and a `classification` field: each point's
component. Writes DIR/cloud.ply (binary, x y z as float32 like a
scanner's export), DIR/truth.npz (per point: temperature_c, component, interior: at least 3 cm from
any component boundary or crease, the facade mesh test's rule) and DIR/survey.toml (the facade's COLMAP model, thermal
images, camera, rig and probes; [reconstruction] points = "cloud.ply", [bake] target = "points").
The cloud is 13 MB (1.1 million points) at 1 cm, so it is not committed: `make samples` writes it here.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from sample_scenes import kit
from sample_scenes.facade import generate as facade

HERE = Path(__file__).resolve().parent
COARSE = ("ground", "roof")  # sampled at 4x the spacing: not what the inspection is about
COARSE_FACTOR = 4


def grid_points(charts, spacing: float):
    """Cell-centred grid points on every chart's cells: positions, components, and each point's
    chart index and (s, t) on it."""
    pts, comps, chart, s_all, t_all = [], [], [], [], []
    for ci, c in enumerate(charts):
        step = spacing * (COARSE_FACTOR if c.component in COARSE else 1)
        ls, lt = c.size
        for s0, s1, t0, t1 in c.cells:
            ns = max(1, int(round((s1 - s0) * ls / step)))
            nt = max(1, int(round((t1 - t0) * lt / step)))
            ss, tt = np.meshgrid(s0 + (np.arange(ns) + 0.5) * (s1 - s0) / ns,
                                 t0 + (np.arange(nt) + 0.5) * (t1 - t0) / nt)
            pts.append(c.point(ss.ravel(), tt.ravel()))
            comps.append(np.full(ss.size, c.component))
            chart.append(np.full(ss.size, ci))
            s_all.append(ss.ravel())
            t_all.append(tt.ravel())
    return tuple(np.concatenate(a) for a in (pts, comps, chart, s_all, t_all))


SURVEY = """name = "Sample facade, point cloud"

[reconstruction]
colmap = "{facade}/colmap/sparse/0"
points = "{points}"

[thermal]
images = "{facade}/thermal"
pairing = "stem"
stem_replace = ["_W", "_T"]
format = "png"
values = "raw"

[thermal.camera]
model = "FULL_OPENCV"
width = 640
height = 512
params = {params}

[thermal.rig]
rotation_wxyz = {rotation}
translation = {translation}

[radiometry]
probes = "{facade}/probes.csv"

[bake]
target = "points"
fusion = "median"
max_incidence_deg = 75
min_views = 1

[components]
source = "classification"
emissivity = 1.0  # the synthetic surfaces are black bodies
min_anomaly_area_m2 = 0.05
{classes}
"""


# the cloud's classification: ASPRS codes for ground (2) and building (6, the wall), user classes
# (64 and up) for the other components, named in the survey's [components.NAME] class = K
CLASSES = {"ground": 2, "wall": 6, "door": 64, "balcony": 65, "roof": 66,
           **{f"window_{k}": 66 + k for k in range(1, 7)}}


def write_ply(path: Path, points: np.ndarray, comps: np.ndarray):
    from plyfile import PlyData, PlyElement

    data = np.empty(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("classification", "u1")])
    data["x"], data["y"], data["z"] = points.T
    data["classification"] = [CLASSES[c] for c in comps]
    PlyData([PlyElement.describe(data, "vertex")], text=False, byte_order="<").write(str(path))


def generate(out: Path, spacing: float = 0.01):
    out.mkdir(parents=True, exist_ok=True)
    charts = facade.charts()
    points, comps, chart, s, t = grid_points(charts, spacing)
    points = points.astype(np.float32).astype(np.float64)  # the truth at the positions the file holds
    truth = facade.temperature(points, comps)
    # the facade's own interior rule: 3 cm from any component boundary or crease (its mesh test's)
    interior = kit.interior_mask(charts, chart, s, t, facade.INTERIOR_MARGIN_M)
    write_ply(out / "cloud.ply", points, comps)
    np.savez_compressed(out / "truth.npz", temperature_c=truth, component=comps, interior=interior,
                        spacing_m=np.float64(spacing))
    (out / "survey.toml").write_text(survey_text(Path(os.path.relpath(facade.HERE, out)).as_posix(), "cloud.ply"))
    return len(points)


def survey_text(facade_folder: str, points: str) -> str:
    """The point survey over the facade's files in facade_folder (relative to the survey, or absolute)."""
    cam = facade.THERMAL_CAMERA
    wall = "\nwarm_delta_c = 1.0\ncold_delta_c = 1.0"  # the facade survey's wall thresholds
    classes = "\n".join(f"[components.{name}]\nclass = {code}" + (wall if name == "wall" else "")
                        for name, code in CLASSES.items())
    return SURVEY.format(facade=facade_folder, points=points, params=list(cam.params), rotation=list(facade.RIG_Q),
                         translation=list(facade.RIG_T), classes=classes)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE)
    parser.add_argument("--spacing", type=float, default=0.01, help="grid spacing on the wall, m")
    args = parser.parse_args(argv)
    n = generate(args.out, args.spacing)
    print(f"{n} points in {args.out / 'cloud.ply'}")


if __name__ == "__main__":
    main()
