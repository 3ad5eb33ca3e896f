"""A flight of N distinct thermal images, end to end: `thermal bake` with its wall time, peak
memory and page faults, for several N, to show that memory does not grow with the views.

    .venv/bin/python bench/flight.py [--views 100 400 1300] [--resolution 2048] [--engine projection]

The flight is the sample facade's 42 poses, cycled: image k is a file of its own (a hard link to
the facade's image k mod 42, under the name IMG_k), with a COLMAP model of N images, so the bake
makes N projectors, N Blender images and N depth maps, as a real flight of N images does.
bench/scale.py cycles the facade's 42 projectors inside one process instead, which measures the
bake's growth but not the scene's. Each cell is one `python -m thermal_addon bake ... --no-cache`
under /usr/bin/time, mean fusion (what a flight's bake keeps least of), into a fresh folder.
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FACADE = ROOT / "sample_scenes" / "facade"
SURVEY = FACADE / "survey_known_line.toml"


def make_flight(n: int, folder: Path) -> Path:
    """The facade as a flight of n distinct images in `folder`; returns its survey file."""
    import pycolmap

    model = pycolmap.Reconstruction(str(FACADE / "colmap" / "sparse" / "0"))
    images = sorted(model.images.values(), key=lambda im: im.name)
    sparse = folder / "colmap" / "sparse" / "0"
    sparse.mkdir(parents=True)
    lines = []
    for cam in model.cameras.values():
        params = " ".join(repr(float(p)) for p in cam.params)
        lines.append(f"{cam.camera_id} {cam.model.name} {cam.width} {cam.height} {params}")
    (sparse / "cameras.txt").write_text("\n".join(lines) + "\n")
    (folder / "thermal").mkdir()
    rows = []
    for k in range(n):
        im = images[k % len(images)]
        pose = im.cam_from_world()
        x, y, z, w = pose.rotation.quat
        tx, ty, tz = pose.translation
        rows.append(f"{k + 1} {w!r} {x!r} {y!r} {z!r} {tx!r} {ty!r} {tz!r} {im.camera_id} IMG_{k:05d}_W.JPG\n")
        stem = Path(im.name).stem.replace("_W", "_T")
        os.link(FACADE / "thermal" / f"{stem}.png", folder / "thermal" / f"IMG_{k:05d}_T.png")
    (sparse / "images.txt").write_text("".join(r + "\n" for r in rows))  # each image: its pose, no 2D points
    (sparse / "points3D.txt").write_text("")
    shutil.copyfile(FACADE / "mesh.obj", folder / "mesh.obj")
    shutil.copyfile(FACADE / "mesh.mtl", folder / "mesh.mtl")
    text = SURVEY.read_text().replace('name = "Sample facade"', f'name = "Facade flight of {n} images"')
    survey = folder / "survey.toml"
    survey.write_text(text)
    return survey


def cell(n: int, resolution: int, engine: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="flight_") as tmp:
        survey = make_flight(n, Path(tmp) / "survey")
        out = Path(tmp) / "twin"
        cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "thermal_addon", "bake", str(survey), "--out", str(out),
               "--resolution", str(resolution), "--fusion", "mean", "--engine", engine, "--no-cache"]
        run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if run.returncode != 0:
            raise RuntimeError(run.stderr[-3000:])
        t = run.stderr

        def field(name):
            return re.search(rf"{re.escape(name)}: (\S+)", t).group(1)

        wall = field("Elapsed (wall clock) time (h:mm:ss or m:ss)").split(":")
        timings = json.loads((out / "report.json").read_text())["timings"]
        return {"views": n, "wall_s": sum(float(p) * 60 ** i for i, p in enumerate(reversed(wall))),
                "peak_gb": int(field("Maximum resident set size (kbytes)")) / 2**20,
                "faults": int(field("Minor (reclaiming a frame) page faults")),
                "kernel_s": float(field("System time (seconds)")), "user_s": float(field("User time (seconds)")),
                "scene_s": timings["scene_s"], "bake_s": timings["total_s"], "outputs_s": timings.get("outputs_s"),
                "projectors_mb": sum(f.stat().st_size for f in (out / "projectors").glob("*")) / 2**20,
                "blend_mb": (out / "thermal_twin.blend").stat().st_size / 2**20}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, nargs="+", default=[100, 400, 1300])
    parser.add_argument("--resolution", type=int, default=2048)
    parser.add_argument("--engine", choices=("projection", "cameralight"), default="projection")
    args = parser.parse_args(argv)
    print(f"facade flight, {args.engine} engine, {args.resolution}^2, mean fusion, whole `thermal bake --no-cache`")
    print(f"{'views':>6} {'wall s':>8} {'s/view':>7} {'scene s':>8} {'bake s':>7} {'outputs s':>9} {'peak GB':>8} "
          f"{'faults':>9} {'kernel %':>8} {'projectors MB':>13} {'.blend MB':>9}")
    for n in args.views:
        r = cell(n, args.resolution, args.engine)
        share = 100 * r["kernel_s"] / (r["kernel_s"] + r["user_s"])
        print(f"{n:>6} {r['wall_s']:>8.1f} {r['wall_s'] / n:>7.3f} {r['scene_s']:>8.1f} {r['bake_s']:>7.1f} "
              f"{r['outputs_s']:>9.1f} {r['peak_gb']:>8.2f} {r['faults']:>9} {share:>8.1f} {r['projectors_mb']:>13.0f} "
              f"{r['blend_mb']:>9.1f}", flush=True)


if __name__ == "__main__":
    main()
