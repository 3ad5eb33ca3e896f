"""The real DJI survey (../shared/datasets/dji_m2ea_nadir): terrain, bake in degrees C, leave-one-out.

    .venv/bin/python tools/demo_real.py [--out out/dji_real] [--resolution 1024] [--holdout 8]

1. A 2.5D terrain mesh from the COLMAP points (thermal_addon/terrain.py).
2. A survey.toml (pairing = "colmap": the thermal images are the COLMAP images; values in degrees
   C through dji-thermal-cli, which `make demo-real` installs) and the full bake (CLI outputs).
3. Leave-one-out: for each held-out view, bake the twin from all the others, project it into the
   held-out view (one ray per pixel into the terrain, texture looked up at the hit) and compare
   with that view's own temperatures over the pixels both cover: median/mean absolute error, RMSE.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)

DATA = ROOT.parent / "shared" / "datasets" / "dji_m2ea_nadir"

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
"""


def make_terrain(out: Path):
    from thermal_twin.thermal_addon.colmap_io import read_model
    from thermal_twin.thermal_addon.terrain import reliable_points, terrain_mesh, write_obj

    model = read_model(DATA / "colmap_sparse")
    centres = np.array([im.cam_from_world.centre for im in model.images.values()])
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    vertices, faces, uv = terrain_mesh(points, viewer=centres.mean(axis=0))
    write_obj(out / "terrain.obj", vertices, faces, uv)
    return len(vertices), len(faces)


def project_twin(texture, renderer_mesh, uv, view):
    """The twin seen from a view: per pixel, the texel at the first hit (NaN where none)."""
    import trimesh

    from thermal_twin.thermal_addon.edge_weights import pixel_rays

    cam = view.camera
    world_from_cam = view.thermal_from_world.inverse()
    dirs = pixel_rays(cam) @ world_from_cam.rotation.T
    origins = np.repeat(world_from_cam.translation[None], len(dirs), 0)
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError:
        from trimesh.ray.ray_triangle import RayMeshIntersector
    tri, ray, loc = RayMeshIntersector(renderer_mesh).intersects_id(origins, dirs, multiple_hits=False,
                                                                   return_locations=True)
    bary = trimesh.triangles.points_to_barycentric(renderer_mesh.triangles[tri], loc)
    hit_uv = np.einsum("ij,ijk->ik", bary, uv[renderer_mesh.faces[tri]])
    res = texture.shape[0]
    col = np.clip((hit_uv[:, 0] * res).astype(int), 0, res - 1)
    row = np.clip((hit_uv[:, 1] * res).astype(int), 0, res - 1)
    out = np.full(len(dirs), np.nan, np.float32)
    out[ray] = texture[row, col]
    return out.reshape(cam.height, cam.width)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "dji_real")
    parser.add_argument("--resolution", type=int, default=1024)
    parser.add_argument("--holdout", type=int, default=8, help="views left out one at a time")
    parser.add_argument("--loo-resolution", type=int, default=512)
    parser.add_argument("--harmonise", choices=("none", "offset", "smooth"), default="none",
                        help="per-view offsets against the consensus (uncooled sensors drift)")
    args = parser.parse_args()
    import bpy
    import trimesh

    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.app.cli import main as cli
    from thermal_twin.thermal_addon.colmap_io import read_model
    from thermal_twin.thermal_addon.survey import load_survey
    from thermal_twin.thermal_addon.thermal_images import read_thermal
    from thermal_twin.thermal_addon.views import pair_views

    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    nv, nf = make_terrain(out)
    print(f"terrain: {nv} vertices, {nf} faces from the COLMAP points")
    survey_path = out / "survey.toml"
    survey_path.write_text(SURVEY.format(colmap=DATA / "colmap_sparse", images=DATA / "images",
                                         resolution=args.resolution, harmonise=args.harmonise))
    t = time.perf_counter()
    if cli(["bake", str(survey_path), "--out", str(out / "twin")]) != 0:
        raise SystemExit("the bake failed")
    print(f"full bake: {time.perf_counter() - t:.0f} s, outputs in {out / 'twin'}")

    survey = load_survey(survey_path).with_bake(resolution=args.loo_resolution)
    lines = (out / "terrain.obj").read_text().splitlines()
    vertices = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("v ")])
    uv = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("vt ")])
    faces = np.array([[int(c.split("/")[0]) - 1 for c in ln.split()[1:]] for ln in lines if ln.startswith("f ")])
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    all_views = pair_views(survey, read_model(survey.colmap))[0]
    held = [all_views[i] for i in np.linspace(0, len(all_views) - 1, args.holdout).round().astype(int)]
    results, errors = [], []
    for view in held:
        bpy.ops.wm.read_homefile(use_empty=True)
        scene_data = survey_scene.build_scene(survey, progress=None, keep=lambda v, name=view.name: v.name != name)
        result = bake_run.bake_survey(scene_data)
        texture = result.texture(result.fusion.result("median").value)
        seen = project_twin(texture, mesh, uv, view)
        own = read_thermal(view.image_path, "dji_rjpeg", rjpeg_celsius=True)
        both = np.isfinite(seen) & np.isfinite(own)
        d = (seen - own)[both]
        errors.append(d)
        results.append({"view": view.name, "pixels": int(both.sum()), "median_abs_c": float(np.median(np.abs(d))),
                        "mean_abs_c": float(np.mean(np.abs(d))), "rmse_c": float(np.sqrt(np.mean(d**2))),
                        "mean_offset_c": float(np.mean(d))})
        r = results[-1]
        print(f"  held out {view.name}: {r['pixels']} px, median |e| {r['median_abs_c']:.2f} C, mean |e| "
              f"{r['mean_abs_c']:.2f} C, RMSE {r['rmse_c']:.2f} C, offset {r['mean_offset_c']:+.2f} C")
    d = np.concatenate(errors)
    summary = {"views": len(held), "harmonise": args.harmonise, "pixels": int(d.size),
               "median_abs_c": float(np.median(np.abs(d))),
               "mean_abs_c": float(np.mean(np.abs(d))), "rmse_c": float(np.sqrt(np.mean(d**2))), "per_view": results}
    (out / "leave_one_out.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"leave-one-out over {len(held)} views: median |e| {summary['median_abs_c']:.2f} C, "
          f"mean |e| {summary['mean_abs_c']:.2f} C, RMSE {summary['rmse_c']:.2f} C  ({out / 'leave_one_out.json'})")


if __name__ == "__main__":
    main()
