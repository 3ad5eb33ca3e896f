"""Mapping a thermography sequence against baking: 1,000 frames of one plate position through the
mapping, and one bake of that position, at the same texture size in the same run; the storage per
frame; and the memory of 250 against 1,000 frames (frames stream through: it should not grow).

    .venv/bin/python bench/sequence.py [--frames 1000] [--resolution 1024]

Each cell is a `thermal` command in a process of its own (its peak RSS is the process's). The
baseline is `thermal bake` of the position's cold frame alone (one view) with each engine: the
CameraLight (Cycles, the default) and the projection engine.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import extension_package  # noqa: F401,E402
from sample_scenes.plate import generate as plate  # noqa: E402


def thermal(*args) -> tuple[float, float, dict]:
    """(wall seconds, peak RSS in GB, the --json summary) of one CLI run in its own process."""
    t = time.perf_counter()
    script = (f"import resource, sys; sys.argv = ['thermal'] + sys.argv[1:]; sys.path.insert(0, {str(ROOT)!r}); "
              "import extension_package; from thermal_twin.thermal_addon.app.cli import main; code = main(); "
              "print('RSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); raise SystemExit(code)")
    run = subprocess.run([sys.executable, "-c", script, *args, "--json"], capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    if run.returncode != 0:
        raise SystemExit(run.stderr[-2000:])
    text = run.stdout
    rss = float(text.rsplit("RSS", 1)[1]) / 1e6  # KiB -> GB
    summary = json.loads(text[text.index("{\n"):text.rindex("}") + 1])
    return wall, rss, summary


def one_position(folder: Path, frames: int) -> Path:
    """A survey of the plate's first position with `frames` frames (the analytic truth plus noise)."""
    pose = dict(plate.POSITIONS)["pos_1"]
    from sample_scenes import kit

    cam_from_world = kit.look_at(pose[0], plate.surface_point(*pose[1]))
    s, z = plate.cast(cam_from_world, plate.CAMERA)
    hit = np.isfinite(s)
    times = np.arange(frames) / plate.RATE_HZ
    rng = np.random.default_rng(1)
    stack = np.lib.format.open_memmap(folder / "sequences" / f"long_{frames}.npy", "w+", np.float32,
                                      (frames,) + s.shape)
    for start in range(0, frames, 100):
        t = times[start:start + 100]
        block = np.full((len(t),) + s.shape, 19.0, np.float32)
        block[:, hit] = plate.truth_frames(s[hit], z[hit], t)
        stack[start:start + len(t)] = block + rng.normal(0, plate.NOISE_C, block.shape).astype(np.float32)
    stack.flush()
    text = (folder / "survey.toml").read_text().split("\n[[sequence]]")[0]
    text += (f'\n[[sequence]]\nname = "pos_1"\nimage = "pos_1.png"\nframes = "sequences/long_{frames}.npy"\n'
             f'frame_rate_hz = {plate.RATE_HZ}\nflash_time_s = {plate.FLASH_S}\ncold_frame = "cold/pos_1.exr"\n')
    path = folder / f"one_{frames}.toml"
    path.write_text(text)
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--resolution", type=int, default=1024)
    args = parser.parse_args()
    res = str(args.resolution)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        plate.generate(folder, with_frames=False)
        (folder / "sequences").mkdir(exist_ok=True)
        bakes = {}
        for engine in ("cameralight", "projection"):
            wall, rss, r = thermal("bake", str(folder / "survey.toml"), "--out", str(folder / f"bake_{engine}"),
                                   "--views", "0:1", "--resolution", res, "--engine", engine, "--no-cache")
            bakes[engine] = {"wall_s": wall, "view_s": r["timings"]["total_s"], "rss_gb": rss}
        cells = {}
        for frames in (args.frames // 4, args.frames):
            survey = one_position(folder, frames)
            wall, rss, r = thermal("sequence", str(survey), "--out", str(folder / f"seq_{frames}"), "--resolution",
                                   res, "--no-cache")
            p = r["positions"][0]
            cells[frames] = {"wall_s": wall, "map_s": p["map_s"], "process_s": r["timings"]["process_s"],
                             "rss_gb": rss, "texels": p["seen_texels"], "read_s": p["read_s"],
                             "gather_s": p["gather_s"], "write_s": p["write_s"], "stack_bytes": p["stack_bytes"]}
        big = cells[args.frames]
        print(f"plate position pos_1 at {res}^2, {big['texels']} texels seen")
        for engine, b in bakes.items():
            print(f"one bake, {engine:<11}: {b['view_s']:.2f} s for the view ({b['wall_s']:.1f} s wall, "
                  f"{b['rss_gb']:.2f} GB peak)")
        for frames, c in cells.items():
            print(f"sequence, {frames:>5} frames: mapping {c['map_s']:.2f} s (reading frames {c['read_s']:.2f}, "
                  f"gathering {c['gather_s']:.2f}, writing {c['write_s']:.2f}), processing {c['process_s']:.2f} s, "
                  f"{c['wall_s']:.1f} s wall, {c['rss_gb']:.2f} GB peak")
        for engine, b in bakes.items():
            print(f"{args.frames} frames mapped = {big['map_s'] / b['view_s']:.2f} bakes ({engine})")
        small_frames = args.frames // 4
        per_frame = (big["stack_bytes"] - cells[small_frames]["stack_bytes"]) / (args.frames - small_frames)
        texel_stack = args.frames * big["texels"] * 4  # the earlier layout: float32 frames x texels
        print(f"storage: {big['stack_bytes'] / 1e6:.1f} MB for {args.frames} frames ({per_frame / 1e3:.1f} kB a frame "
              f"beyond the taps' {(big['stack_bytes'] - per_frame * args.frames) / 1e6:.1f} MB); a texel-by-time stack "
              f"would be {texel_stack / 1e6:.0f} MB ({big['stack_bytes'] / texel_stack:.3f} of it)")
        small = cells[args.frames // 4]
        print(f"peak memory, {args.frames} vs {args.frames // 4} frames: {big['rss_gb'] / small['rss_gb']:.2f}x")


if __name__ == "__main__":
    main()
