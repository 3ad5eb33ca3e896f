"""Generate the plate sample: flash thermography of a curved composite panel (deterministic).

    python -m sample_scenes.plate.generate [--out DIR]

A section of a cylinder (radius 2 m, 2.0 m of arc by 1.2 m, seen from its concave side, like
the inside of a hull or a blade shell) of a CFRP-like laminate (through-thickness diffusivity
4e-7 m^2/s), with four flat-bottomed delaminations at known positions, radii and depths. After an
instantaneous flash at FLASH_S the surface temperature is the 1D analytic solution: away from a
defect a semi-infinite body, A / sqrt(pi t); above a defect of depth L an adiabatic layer, A /
sqrt(pi t) (1 + 2 sum_n exp(-n^2 L^2 / (alpha t))) (no lateral diffusion, so a defect's edge is
sharp). Before the flash the panel is at its ambient field. Four camera positions with a
wide-angle fisheye lens (160 x 128, OPENCV_FISHEYE) overlap; each records FRAMES frames at RATE_HZ
with the noise of a cooled camera (0.02 C), and a cold frame (the mean of 32 pre-flash frames).

Writes DIR/colmap/sparse/0 (the positions as COLMAP images), DIR/mesh.obj (the panel, one UV chart),
DIR/cold/pos_N.exr (each position's cold frame: the [thermal] images of the passive twin),
DIR/sequences/pos_N.npy (frames, T x H x W float32: 16 MB each, so not committed: `make samples`
or the tests write them), DIR/survey.toml and DIR/truth.json.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from sample_scenes import kit
from thermal_twin.thermal_addon.camera.models import Camera

HERE = Path(__file__).resolve().parent
SEED = 11
RADIUS = 2.0  # m; the panel is the cylinder x^2 + y^2 = R^2 for |theta| <= HALF_ARC / R, 0 <= z <= HEIGHT
HALF_ARC = 1.0
HEIGHT = 1.2
ALPHA = 4e-7  # m^2/s, through-thickness diffusivity of a CFRP laminate
AMPLITUDE = 2.5  # Q / effusivity, C sqrt(s): 10 C above ambient 20 ms after the flash
RATE_HZ = 25.0
FRAMES = 300  # 12 s
FLASH_S = 0.1  # the flash fires between frames 2 and 3
NOISE_C = 0.02
SERIES_TERMS = 12
COLD_FRAMES = 32  # the cold frame: the mean of this many frames before the flash
CAMERA = Camera("OPENCV_FISHEYE", 160, 128, (130.0, 130.0, 80.3, 63.7, 0.05, -0.02, 0.004, -0.0008))
# (arc position s along the panel, height z, radius, depth), metres
DEFECTS = {
    "shallow": (-0.55, 0.35, 0.07, 0.0006),
    "middle": (0.10, 0.75, 0.08, 0.0010),
    "deep": (0.60, 0.40, 0.09, 0.0015),
    "deepest": (-0.25, 0.90, 0.09, 0.0020),
}
POSITIONS = {  # camera centre, and the point of the panel it looks at (s, z)
    "pos_1": ((-0.45, 0.90, 0.40), (-0.45, 0.42)),
    "pos_2": ((0.45, 0.90, 0.40), (0.45, 0.42)),
    "pos_3": ((-0.40, 0.90, 0.85), (-0.40, 0.80)),
    "pos_4": ((0.40, 0.90, 0.85), (0.40, 0.80)),
}
GRID = (80, 40)  # mesh quads along the arc and up
TEXTURE = 256


def surface_point(s, z):
    theta = np.asarray(s, np.float64) / RADIUS
    return np.stack([RADIUS * np.sin(theta), RADIUS * np.cos(theta), np.asarray(z, np.float64)], axis=-1)


def ambient(s, z):
    """The panel before the flash: 20 C with a gentle gradient (a hangar is warmer at the top)."""
    return 20.0 + 0.4 * np.asarray(z) + 0.1 * np.asarray(s)


def defect_depth(s, z) -> np.ndarray:
    """Depth of the defect under each surface point, inf where the laminate is sound."""
    s, z = np.asarray(s, np.float64), np.asarray(z, np.float64)
    depth = np.full(np.broadcast(s, z).shape, np.inf)
    for ds, dz, r, d in DEFECTS.values():
        depth = np.where((s - ds) ** 2 + (z - dz) ** 2 <= r * r, np.minimum(depth, d), depth)
    return depth


def rise(t, depth) -> np.ndarray:
    """Surface temperature rise t seconds after the flash (0 before), over a defect at `depth`."""
    t = np.asarray(t, np.float64)
    depth = np.asarray(depth, np.float64)
    after = t > 0
    tt = np.where(after, t, 1.0)
    base = AMPLITUDE / np.sqrt(math.pi * tt)
    series = np.zeros(np.broadcast(tt, depth).shape)
    finite = np.isfinite(depth)
    d = np.where(finite, depth, 0.0)
    for n in range(1, SERIES_TERMS + 1):
        series += np.where(finite, np.exp(-(n * d) ** 2 / (ALPHA * tt)), 0.0)
    return np.where(after, base * (1.0 + 2.0 * series), 0.0)


def frame_times() -> np.ndarray:
    return np.arange(FRAMES) / RATE_HZ


def truth_frames(s, z, times) -> np.ndarray:
    """(len(times), n) temperatures of surface points (s, z) at the frame times (no noise)."""
    return ambient(s, z)[None] + rise(np.asarray(times)[:, None] - FLASH_S, defect_depth(s, z)[None])


def cast(pose, camera):
    """Each pixel centre's (s, z) on the panel, NaN where the ray misses it (rays from inside the
    cylinder: the far root of |origin + t d|_xy = R)."""
    h, w = camera.height, camera.width
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    xy = np.column_stack([cols.ravel() + 0.5, rows.ravel() + 0.5])
    world_from_cam = pose.inverse()
    d = camera.ray_from_img(xy) @ world_from_cam.rotation.T
    o = world_from_cam.translation
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[0] * d[:, 0] + o[1] * d[:, 1])
    c = o[0] ** 2 + o[1] ** 2 - RADIUS ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)
        p = o + t[:, None] * d
        s = RADIUS * np.arctan2(p[:, 0], p[:, 1])
    hit = np.isfinite(t) & (t > 0) & (np.abs(s) <= HALF_ARC) & (p[:, 2] >= 0) & (p[:, 2] <= HEIGHT)
    s = np.where(hit, s, np.nan)
    z = np.where(hit, p[:, 2], np.nan)
    return s.reshape(h, w), z.reshape(h, w)


def write_mesh(path: Path):
    """The panel as a grid of quads with one UV chart (u along the arc, v up), faces toward the axis."""
    ns, nz = GRID
    s = np.linspace(-HALF_ARC, HALF_ARC, ns + 1)
    z = np.linspace(0.0, HEIGHT, nz + 1)
    ss, zz = np.meshgrid(s, z)
    v = surface_point(ss.ravel(), zz.ravel())
    margin = 4 / TEXTURE
    span = 1 - 2 * margin
    # one chart keeping the surface's aspect (2.0 x 1.2 m): u spans the arc, v the height
    u = margin + (ss.ravel() + HALF_ARC) / (2 * HALF_ARC) * span
    vv = margin + zz.ravel() / HEIGHT * span * (HEIGHT / (2 * HALF_ARC))
    lines = ["# Thermal Twin sample: a curved composite panel (generated; see generate.py)", "mtllib mesh.mtl"]
    lines += [f"v {x:.6f} {y:.6f} {h:.6f}" for x, y, h in v]
    lines += [f"vt {a:.8f} {b:.8f}" for a, b in zip(u, vv)]
    lines.append("usemtl laminate")  # the component: one laminate
    for j in range(nz):
        for i in range(ns):
            a, b = j * (ns + 1) + i + 1, j * (ns + 1) + i + 2
            c, d = (j + 1) * (ns + 1) + i + 2, (j + 1) * (ns + 1) + i + 1
            # wound so that the normal points toward the cylinder's axis (the cameras' side)
            lines.append(f"f {a}/{a} {b}/{b} {c}/{c} {d}/{d}")
    path.write_text("\n".join(lines) + "\n")
    path.with_suffix(".mtl").write_text("newmtl laminate\nKd 0.5 0.5 0.5\n")


SURVEY_HEAD = """name = "Plate (flash thermography)"

[reconstruction]
colmap = "colmap/sparse/0"
mesh = "mesh.obj"

[thermal]
images = "cold"
pairing = "colmap"
format = "exr"
values = "celsius"

[bake]
resolution = {res}
fusion = "mean"
max_incidence_deg = 75
edge_margin_px = 1

[thermography]
tsr_order = 5
ppt_frequencies_hz = [0.17, 0.33, 0.5]
"""

SEQUENCE = """
[[sequence]]
name = "{name}"
image = "{name}.png"
frames = "sequences/{name}.npy"
frame_rate_hz = {rate}
flash_time_s = {flash}
cold_frame = "cold/{name}.exr"
"""


def generate(out: Path, with_frames: bool = True):
    rng = np.random.default_rng(SEED)
    out.mkdir(parents=True, exist_ok=True)
    write_mesh(out / "mesh.obj")
    poses = [(f"{name}.png", kit.look_at(centre, surface_point(*target))) for name, (centre, target) in
             POSITIONS.items()]
    # sparse points: a grid on the panel, each seen by the positions whose image it falls in
    gs, gz = np.meshgrid(np.linspace(-0.95, 0.95, 40), np.linspace(0.05, 1.15, 24))
    pts = surface_point(gs.ravel(), gz.ravel())
    observers = []
    for p in pts:
        seen = []
        for k, (_, pose) in enumerate(poses):
            xy = CAMERA.img_from_cam(pose.apply(p[None]))[0]
            if np.all(np.isfinite(xy)) and 0 <= xy[0] < CAMERA.width and 0 <= xy[1] < CAMERA.height:
                seen.append(k)
        observers.append(seen)
    kit.write_colmap(out / "colmap" / "sparse" / "0", CAMERA, poses, pts, np.full((len(pts), 3), 128),
                     observers)
    (out / "cold").mkdir(exist_ok=True)
    (out / "sequences").mkdir(exist_ok=True)
    times = frame_times()
    for name, pose in poses:
        stem = name[:-4]
        s, z = cast(pose, CAMERA)
        hit = np.isfinite(s)
        frames = np.full((FRAMES,) + s.shape, 19.0, np.float32)  # the wall behind the panel, unheated
        frames[:, hit] = truth_frames(s[hit], z[hit], times)
        frames += rng.normal(0.0, NOISE_C, frames.shape).astype(np.float32)
        cold = np.full(s.shape, 19.0)
        cold[hit] = ambient(s[hit], z[hit])
        cold = cold + rng.normal(0.0, NOISE_C / math.sqrt(COLD_FRAMES), cold.shape)
        kit.write_exr(out / "cold" / f"{stem}.exr", cold)
        if with_frames:
            np.save(out / "sequences" / f"{stem}.npy", frames)
    text = SURVEY_HEAD.format(res=TEXTURE) + "".join(
        SEQUENCE.format(name=name[:-4], rate=RATE_HZ, flash=FLASH_S) for name, _ in poses)
    (out / "survey.toml").write_text(text)
    kit.dump_json(out / "truth.json", {
        "radius_m": RADIUS, "half_arc_m": HALF_ARC, "height_m": HEIGHT, "alpha_m2_s": ALPHA,
        "amplitude_c_sqrt_s": AMPLITUDE, "rate_hz": RATE_HZ, "frames": FRAMES, "flash_s": FLASH_S,
        "noise_c": NOISE_C,
        "defects": {k: {"s_m": v[0], "z_m": v[1], "radius_m": v[2], "depth_m": v[3],
                        "centre": surface_point(v[0], v[1]).tolist()} for k, v in DEFECTS.items()},
        "surface": "x = R sin(s / R), y = R cos(s / R), z; the temperature: generate.truth_frames",
    })


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE)
    parser.add_argument("--no-frames", action="store_true", help="only the committed files, not the frame stacks")
    args = parser.parse_args()
    generate(args.out, not args.no_frames)
    print(json.dumps({"out": str(args.out)}))


if __name__ == "__main__":
    main()
