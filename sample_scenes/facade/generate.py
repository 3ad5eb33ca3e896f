"""Generate the facade sample survey (deterministic): mesh, COLMAP model, thermal images, truth.

    python -m sample_scenes.facade.generate [--out DIR] [--clean] [--views 0,3,7]

--clean writes the noise-free, reflection-free variant; --views renders only those views (the
determinism test regenerates a few and compares bytes). See sample_scenes/README.md.
"""

from __future__ import annotations

import argparse
import csv
import shutil
from pathlib import Path

import numpy as np

from sample_scenes import kit
from thermal_twin.thermal_addon.base.conventions import Rigid3
from thermal_twin.thermal_addon.camera.models import Camera

HERE = Path(__file__).resolve().parent
SEED = 20261213
SKY_C = -20.0
SLOPE, INTERCEPT = 0.01, -100.0  # temperature_c = SLOPE * raw + INTERCEPT (raw: 16-bit counts)
NOISE_C = 0.05
TEXTURE = 2048
INTERIOR_MARGIN_M = 0.03

RGB_CAMERA = Camera("OPENCV", 4000, 3000, (3000.0, 3000.0, 2003.2, 1497.5, -0.05, 0.02, 0.0005, -0.0003))
THERMAL_CAMERA = Camera(
    "FULL_OPENCV", 640, 512,
    (500.0, 501.5, 329.0, 247.5, -0.35, 0.12, 0.0012, -0.0009, 0.01, 0.01, 0.002, 0.0005),
)
# thermal_from_rgb: 0.5 deg about a tilted axis, 5.2 cm offset (DESIGN.md sign convention)
_AXIS = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
_HALF = np.radians(0.5) / 2
RIG_Q = (float(np.cos(_HALF)), *(float(a) for a in np.sin(_HALF) * _AXIS))
RIG_T = (0.05, -0.012, 0.008)
THERMAL_FROM_RGB = Rigid3.from_quaternion(RIG_Q, RIG_T)

WINDOWS = {  # name: (x0, x1, z0, z1)
    "window_1": (1.0, 2.4, 0.9, 2.3),
    "window_2": (3.2, 4.6, 0.9, 2.3),
    "window_3": (8.4, 9.8, 0.9, 2.3),
    "window_4": (1.0, 2.4, 4.0, 5.4),
    "window_5": (5.3, 6.7, 4.0, 5.4),
    "window_6": (9.6, 11.0, 4.0, 5.4),
}
DOOR = (5.4, 6.6, 0.0, 2.2)
BALCONY = (4.0, 8.0, 3.0, 3.2, 1.2)  # x0, x1, z0, z1, depth
WALL_W, WALL_H = 12.0, 7.0
GLASS_DEPTH, DOOR_DEPTH = 0.05, 0.03

COMPONENT_BASE = {"glass": 11.0, "reveal": 13.0, "door": 16.0, "balcony": 12.0, "soffit": 17.0}
BRIDGE = {"amplitude": 3.0, "sigma_m": 0.3}
DAMP = {"amplitude": -2.0, "sigma_m": 0.4, "centre_xz": (11.0, 0.75)}
LEAK = {"amplitude": 4.0, "sigma_m": 0.15, "window": "window_3"}
ANOMALY_THRESHOLD_C = 1.0


def charts() -> list[kit.Chart]:
    out = []
    holes = list(WINDOWS.values()) + [DOOR, BALCONY[:4]]
    out.append(kit.quad("wall", "wall", (0, 0, 0), (WALL_W, 0, 0), (0, 0, WALL_H),
                        kit.wall_cells(WALL_W, WALL_H, holes)))
    for name, (x0, x1, z0, z1) in WINDOWS.items():
        out += _recess(name, name, x0, x1, z0, z1, GLASS_DEPTH, inner=name + "_glass")
    out += _recess("door", "door", *DOOR, DOOR_DEPTH, inner="door_leaf", floor=False)
    x0, x1, z0, z1, depth = BALCONY
    out += [
        kit.quad("balcony_top", "balcony", (x0, -depth, z1), (x1 - x0, 0, 0), (0, depth, 0)),
        kit.quad("balcony_bottom", "balcony", (x0, 0, z0), (x1 - x0, 0, 0), (0, -depth, 0)),
        kit.quad("balcony_front", "balcony", (x0, -depth, z0), (x1 - x0, 0, 0), (0, 0, z1 - z0)),
        kit.quad("balcony_left", "balcony", (x0, 0, z0), (0, -depth, 0), (0, 0, z1 - z0)),
        kit.quad("balcony_right", "balcony", (x1, -depth, z0), (0, depth, 0), (0, 0, z1 - z0)),
    ]
    out += [
        kit.quad("roof", "roof", (-0.3, -0.5, WALL_H), (WALL_W + 0.6, 0, 0), (0, 4.5, 2.5)),
        kit.quad("roof_soffit", "roof", (-0.3, 0, WALL_H), (WALL_W + 0.6, 0, 0), (0, -0.5, 0)),
        kit.quad("ground", "ground", (-2, -10, 0), (16, 0, 0), (0, 10, 0)),
    ]
    return out


def _recess(prefix, component, x0, x1, z0, z1, depth, inner, floor=True):
    """Reveals (left, right, bottom, top) and the recessed inner face of an opening."""
    w, h = x1 - x0, z1 - z0
    faces = [
        kit.quad(prefix + "_reveal_left", component, (x0, 0, z0), (0, depth, 0), (0, 0, h)),
        kit.quad(prefix + "_reveal_right", component, (x1, depth, z0), (0, -depth, 0), (0, 0, h)),
        kit.quad(prefix + "_reveal_top", component, (x0, 0, z1), (w, 0, 0), (0, depth, 0)),
        kit.quad(inner, component, (x0, depth, z0), (w, 0, 0), (0, 0, h)),
    ]
    if floor:
        faces.append(kit.quad(prefix + "_reveal_bottom", component, (x0, depth, z0), (w, 0, 0), (0, -depth, 0)))
    return faces


def _dist_to_rect(x, z, rect):
    x0, x1, z0, z1 = rect
    dx = np.maximum(np.maximum(x0 - x, 0), x - x1)
    dz = np.maximum(np.maximum(z0 - z, 0), z - z1)
    return np.hypot(dx, dz)


def wall_terms(x, z) -> dict:
    """The three anomalies of the wall, each as its own field (the truth adds them to 15 C)."""
    bridge = BRIDGE["amplitude"] * np.exp(-_dist_to_rect(x, z, BALCONY[:4]) ** 2 / (2 * BRIDGE["sigma_m"] ** 2))
    cx, cz = DAMP["centre_xz"]
    damp = DAMP["amplitude"] * np.exp(-((x - cx) ** 2 + (z - cz) ** 2) / (2 * DAMP["sigma_m"] ** 2))
    d = _dist_to_rect(x, z, WINDOWS[LEAK["window"]])
    leak = LEAK["amplitude"] * np.exp(-(d**2) / (2 * LEAK["sigma_m"] ** 2))
    return {"thermal_bridge": bridge, "damp_patch": damp, "window_3_leak": leak}


def temperature(points: np.ndarray, components: np.ndarray) -> np.ndarray:
    """Ground truth T (degrees C) at surface points of the given components."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    t = np.full(len(points), np.nan)
    wall = components == "wall"
    t[wall] = 15.0 + sum(wall_terms(x[wall], z[wall]).values())
    for name in WINDOWS:
        m = components == name
        glass = m & (y >= GLASS_DEPTH - 1e-6)
        t[m] = COMPONENT_BASE["reveal"]
        t[glass] = COMPONENT_BASE["glass"]
    t[components == "door"] = COMPONENT_BASE["door"]
    t[components == "balcony"] = COMPONENT_BASE["balcony"]
    roof = components == "roof"
    slope = np.clip((y[roof] + 0.5) / 4.5, 0.0, 1.0)
    soffit = np.abs(z[roof] - WALL_H) < 1e-6
    t[roof] = np.where(soffit & (y[roof] <= 1e-6), COMPONENT_BASE["soffit"], 18.0 + 4.0 * slope)
    ground = components == "ground"
    t[ground] = 8.0 + 2.0 * np.exp(-np.abs(y[ground]) / 2.0)
    return t


def rgb_poses() -> list[tuple[str, Rigid3]]:
    """A zig-zag survey 5-8 m from the wall at three heights, a high row, and oblique views."""
    poses = []
    k = 0
    for row, z in enumerate((1.7, 4.2, 6.6)):
        for i, x in enumerate(np.linspace(0.8, 11.2, 9)):
            y = -5.5 if (i + row) % 2 == 0 else -7.5
            poses.append((f"IMG_{k:04d}", kit.look_at((x, y, z), (x + 0.3 * np.sin(i), 0.0, z - 0.4))))
            k += 1
    for i, x in enumerate(np.linspace(1.5, 10.5, 6)):  # from above: balcony top and roof, wall below hidden
        poses.append((f"IMG_{k:04d}", kit.look_at((x, -6.0, 9.5), (x, 0.0, 3.0 + 0.2 * i))))
        k += 1
    for i, (x, yaw) in enumerate([(-3.0, 35), (-2.0, 30), (15.0, -35), (14.0, -30), (-1.0, 20), (13.0, -20)]):
        z = 2.5 + 1.5 * (i % 3)
        target = (x + 6.0 * np.tan(np.radians(yaw)), 0.0, z)
        poses.append((f"IMG_{k:04d}", kit.look_at((x, -6.0, z), target)))
        k += 1
    for x in (4.5, 6.0, 7.5):  # low, looking up under the balcony
        poses.append((f"IMG_{k:04d}", kit.look_at((x, -4.5, 0.8), (x, 0.0, 3.0))))
        k += 1
    return poses


REFLECTION_VIEWS = {  # view index: list of (point on the surface, amplitude C, sigma m)
    3: [((5.9, GLASS_DEPTH, 4.8), 8.0, 0.25)],
    10: [((6.1, GLASS_DEPTH, 4.6), 9.0, 0.25), ((2.6, 0.0, 6.0), 7.0, 0.3)],
    12: [((2.8, 0.0, 6.2), 6.5, 0.3)],
    19: [((5.8, GLASS_DEPTH, 4.7), 10.0, 0.2)],
    27: [((3.0, 0.0, 6.1), 6.0, 0.3)],
}


def reflection(view: int):
    blobs = REFLECTION_VIEWS.get(view)
    if not blobs:
        return None

    def extra(points, components):
        out = np.zeros(len(points))
        for centre, amplitude, sigma in blobs:
            d2 = np.sum((points - np.asarray(centre)) ** 2, axis=1)
            out += amplitude * np.exp(-d2 / (2 * sigma**2))
        return out

    return extra


def raw_counts(t_c: np.ndarray) -> np.ndarray:
    return np.clip(np.rint((t_c - INTERCEPT) / SLOPE), 0, 65535).astype(np.uint16)


def render_views(out: Path, cs, views, clean: bool):
    renderer = kit.Renderer(cs, temperature, SKY_C)
    folder = out / ("thermal_clean" if clean else "thermal")
    folder.mkdir(parents=True, exist_ok=True)
    for i, (name, rgb_from_world) in enumerate(rgb_poses()):
        if views is not None and i not in views:
            continue
        pose = THERMAL_FROM_RGB @ rgb_from_world
        image = renderer.render(THERMAL_CAMERA, pose, extra=None if clean else reflection(i))
        if not clean:
            image = image + np.random.default_rng(SEED + i).normal(0.0, NOISE_C, image.shape)
        kit.write_png16(folder / f"{name}_T.png", raw_counts(image))


def sparse_points(renderer, cs, poses, rng):
    pts, comps = kit.surface_samples(cs, 6.0, rng)
    centres = [pose.centre for _, pose in poses]
    vis = np.stack([renderer.visible(pts, c) for c in centres], axis=1)
    for ii, (_, pose) in enumerate(poses):
        px = RGB_CAMERA.img_from_cam(pose.apply(pts))
        inside = np.all(np.isfinite(px), axis=1) & (px[:, 0] >= 0) & (px[:, 0] < RGB_CAMERA.width) & (
            px[:, 1] >= 0) & (px[:, 1] < RGB_CAMERA.height)
        vis[:, ii] &= inside
    observers = [list(np.flatnonzero(v)) for v in vis]
    t = temperature(pts, comps)
    grey = np.clip(60 + 8 * (t - 8), 0, 255).astype(np.uint8)
    rgb = np.stack([grey, grey, (grey * 0.8).astype(np.uint8)], axis=1)
    return pts, rgb, observers


def truth_texture(cs, chart_of_texel, points):
    """T at every texel centre (NaN off the charts) and each texel's component."""
    names = [c.component for c in cs]
    comp = np.array(names)[np.maximum(chart_of_texel, 0)]
    comp[chart_of_texel < 0] = ""
    valid = chart_of_texel >= 0
    t = np.full(chart_of_texel.shape, np.nan)
    t[valid] = temperature(points[valid], comp[valid])
    return t, comp


def truth_statistics(cs, spacing=0.004):
    """Area-weighted statistics per component: midpoint rule on every cell at 4 mm spacing.

    (Counting texels instead would over-weight thin parts such as the 5 cm reveals, whose
    width is a few texels rounded.)"""
    values, weights, comps = [], [], []
    for c in cs:
        ls, lt = c.size
        for s0, s1, t0, t1 in c.cells:
            ns = max(1, int(np.ceil((s1 - s0) * ls / spacing)))
            nt = max(1, int(np.ceil((t1 - t0) * lt / spacing)))
            ss, tt = np.meshgrid(s0 + (np.arange(ns) + 0.5) * (s1 - s0) / ns,
                                 t0 + (np.arange(nt) + 0.5) * (t1 - t0) / nt)
            p = c.point(ss.ravel(), tt.ravel())
            values.append(temperature(p, np.full(len(p), c.component)))
            weights.append(np.full(len(p), (s1 - s0) * ls * (t1 - t0) * lt / len(p)))
            comps.append(np.full(len(p), c.component))
    values, weights, comps = np.concatenate(values), np.concatenate(weights), np.concatenate(comps)
    stats = {}
    for name in dict.fromkeys(c.component for c in cs):
        m = comps == name
        v, w = values[m], weights[m]
        order = np.argsort(v)
        cw = np.cumsum(w[order]) / w.sum()
        stats[name] = {"area_m2": float(w.sum()), "mean_c": float(np.average(v, weights=w)), "min_c": float(v.min()),
                       "max_c": float(v.max()), "p95_c": float(v[order][np.searchsorted(cw, 0.95)])}
    return stats


def anomalies(step=0.005):
    """Centroid (3D) and area of each wall anomaly above the threshold, on a fine grid of the wall."""
    xs = np.arange(step / 2, WALL_W, step)
    zs = np.arange(step / 2, WALL_H, step)
    x, z = np.meshgrid(xs, zs)
    on_wall = kit.quad("w", "wall", (0, 0, 0), (WALL_W, 0, 0), (0, 0, WALL_H),
                       kit.wall_cells(WALL_W, WALL_H, list(WINDOWS.values()) + [DOOR, BALCONY[:4]])).inside(
        x / WALL_W, z / WALL_H)
    out = {}
    for name, field in wall_terms(x, z).items():
        m = on_wall & (np.abs(field) > ANOMALY_THRESHOLD_C)
        out[name] = {
            "kind": "cold" if name == "damp_patch" else "warm",
            "threshold_c": ANOMALY_THRESHOLD_C,
            "area_m2": float(m.sum() * step * step),
            "centroid": [float(x[m].mean()), 0.0, float(z[m].mean())],
            "peak_delta_c": float(field[m].max() if name != "damp_patch" else field[m].min()),
        }
    return out


def probes(rng):
    spots = [("wall", (0.6, 0, 3.5)), ("wall", (3.0, 0, 3.6)), ("wall", (6.0, 0, 3.9)), ("wall", (10.8, 0, 0.8)),
             ("wall", (7.5, 0, 2.5)), ("wall", (11.3, 0, 6.0)), ("wall", (3.8, 0, 6.2)), ("wall", (9.0, 0, 2.6)),
             ("door", (6.0, DOOR_DEPTH, 1.2)), ("door", (5.7, DOOR_DEPTH, 0.6)),
             ("balcony", (6.0, -0.6, 3.2)), ("balcony", (5.0, -1.2, 3.1))]
    rows = []
    for comp, p in spots:
        t = float(temperature(np.array([p], dtype=float), np.array([comp]))[0])
        rows.append((*p, round(t + rng.normal(0, 0.1), 4), comp, round(t, 4)))
    return rows


SURVEY = """name = "Sample facade"

[reconstruction]
colmap = "colmap/sparse/0"
mesh = "mesh.obj"

[thermal]
images = "{images}"
pairing = "stem"
stem_replace = ["_W", "_T"]
format = "png"
values = "raw"

[thermal.camera]
model = "FULL_OPENCV"
width = 640
height = 512
params = [{params}]

[thermal.rig]
rotation_wxyz = [{rig_q}]
translation = [{rig_t}]

[radiometry]
{radiometry}

[bake]
resolution = 2048
fusion = "{fusion}"
max_incidence_deg = 75
min_views = 1
device = "CPU"

[components]
source = "materials"
emissivity = 1.0  # the synthetic surfaces are black bodies
min_anomaly_area_m2 = 0.05

[components.wall]  # the inspection thresholds of the wall (the others keep the default +-3 C)
warm_delta_c = {anomaly}
cold_delta_c = {anomaly}
"""


def write_surveys(out: Path):
    common = dict(anomaly=repr(ANOMALY_THRESHOLD_C),
                  params=", ".join(repr(p) for p in THERMAL_CAMERA.params), rig_q=", ".join(repr(q) for q in RIG_Q),
                  rig_t=", ".join(repr(t) for t in RIG_T))
    (out / "survey.toml").write_text(SURVEY.format(images="thermal", radiometry='probes = "probes.csv"',
                                                   fusion="median", **common))
    known = f"slope = {SLOPE!r}\nintercept = {INTERCEPT!r}"
    (out / "survey_known_line.toml").write_text(SURVEY.format(images="thermal", radiometry=known, fusion="median",
                                                              **common))
    (out / "survey_clean.toml").write_text(SURVEY.format(images="thermal_clean", radiometry=known, fusion="mean",
                                                         **common))


def generate(out: Path, clean=False, views=None, static=True):
    import cv2

    out.mkdir(parents=True, exist_ok=True)
    cs = charts()
    kit.pack_atlas(cs, gutter_texels=8, resolution=TEXTURE)
    if static:
        rng = np.random.default_rng(SEED)
        kit.write_obj(out / "mesh.obj", cs)
        kit.write_ply_without_uv(out / "mesh_no_uv.ply", cs)
        renderer = kit.Renderer(cs, temperature, SKY_C)
        poses = rgb_poses()
        pts, rgb, observers = sparse_points(renderer, cs, poses, rng)
        colmap = out / "colmap" / "sparse" / "0"
        if colmap.exists():
            shutil.rmtree(colmap)
        kit.write_colmap(colmap, RGB_CAMERA, [(n + "_W.JPG", p) for n, p in poses], pts, rgb, observers,
                         keypoint_noise_px=0.3, seed=SEED)
        chart_of_texel, s, t, points = kit.texel_positions(cs, TEXTURE)
        truth_t, comp = truth_texture(cs, chart_of_texel, points)
        stats = truth_statistics(cs)
        # files are top-down: flip Blender's bottom-up rows
        kit.write_exr(out / "truth_temperature.exr", truth_t[::-1])
        interior = kit.interior_mask(cs, chart_of_texel, s, t, INTERIOR_MARGIN_M)
        cv2.imwrite(str(out / "truth_interior.png"), (interior[::-1] * 255).astype(np.uint8))
        names = list(dict.fromkeys(c.component for c in cs))
        comp_index = np.zeros(chart_of_texel.shape, dtype=np.uint8)
        for i, name in enumerate(names):
            comp_index[comp == name] = i + 1
        cv2.imwrite(str(out / "truth_component.png"), comp_index[::-1])
        with open(out / "probes.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["x", "y", "z", "temperature_c"])
            rows = probes(rng)
            for r in rows:
                w.writerow(r[:4])
        kit.dump_json(out / "truth.json", {
            "radiometric_line": {"slope": SLOPE, "intercept": INTERCEPT,
                                 "formula": "temperature_c = slope * raw + intercept"},
            "noise_sigma_c": NOISE_C,
            "sky_c": SKY_C,
            "rig": {"rotation_wxyz": list(RIG_Q), "translation": list(RIG_T)},
            "rgb_camera": {"model": RGB_CAMERA.model, "width": 4000, "height": 3000, "params": list(RGB_CAMERA.params)},
            "thermal_camera": {"model": THERMAL_CAMERA.model, "width": 640, "height": 512,
                               "params": list(THERMAL_CAMERA.params)},
            "texture": {"resolution": TEXTURE, "files": ["truth_temperature.exr", "truth_interior.png",
                                                         "truth_component.png"],
                        "component_index": {str(i + 1): n for i, n in enumerate(names)},
                        "interior_margin_m": INTERIOR_MARGIN_M},
            "components": stats,
            "anomalies": anomalies(),
            "reflection_views": {f"IMG_{k:04d}": [{"centre": list(c), "amplitude_c": a, "sigma_m": s_}
                                                 for c, a, s_ in v] for k, v in REFLECTION_VIEWS.items()},
            "probes": [{"xyz": list(r[:3]), "measured_c": r[3], "component": r[4], "true_c": r[5]} for r in rows],
            "views": len(poses),
        })
        write_surveys(out)
    render_views(out, cs, views, clean)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE)
    parser.add_argument("--clean", action="store_true", help="noise-free, reflection-free thermal images")
    parser.add_argument("--views", help="comma-separated view indices to render (default: all)")
    parser.add_argument("--no-static", action="store_true", help="only render thermal images")
    args = parser.parse_args(argv)
    views = None if args.views is None else {int(v) for v in args.views.split(",") if v}
    generate(args.out, clean=args.clean, views=views, static=not args.no_static)


if __name__ == "__main__":
    main()
