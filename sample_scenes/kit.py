"""Building blocks of the sample-survey generators: planar charts, meshes, UV atlas, renderer.

A scene is a list of *charts*: planar rectangles (origin + two edge vectors, in metres) mapped
affinely onto a rectangle of the UV atlas, each carrying a component name and a list of cells
(sub-rectangles in the chart's own [0, 1]^2 parameters) that are actually surface. A wall with
window holes is one chart with several cells, so the whole wall shares one continuous UV map.

The renderer shares no code with the baker: it casts rays from each thermal pixel (through the
camera model's inverse distortion) into the mesh with trimesh/embree and evaluates the analytic
temperature at the hit.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")


@dataclass
class Chart:
    name: str  # unique chart name
    component: str
    origin: np.ndarray  # (3,) corner at (s, t) = (0, 0)
    edge_s: np.ndarray  # (3,) vector to (1, 0)
    edge_t: np.ndarray  # (3,) vector to (0, 1)
    cells: list = field(default_factory=lambda: [(0.0, 1.0, 0.0, 1.0)])  # (s0, s1, t0, t1)
    uv_rect: tuple = (0.0, 0.0, 1.0, 1.0)  # u0, v0, u1, v1 in the atlas

    @property
    def size(self) -> tuple[float, float]:
        return float(np.linalg.norm(self.edge_s)), float(np.linalg.norm(self.edge_t))

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.edge_s, self.edge_t)
        return n / np.linalg.norm(n)

    def point(self, s, t) -> np.ndarray:
        s, t = np.asarray(s, dtype=np.float64), np.asarray(t, dtype=np.float64)
        return self.origin + s[..., None] * self.edge_s + t[..., None] * self.edge_t

    def uv(self, s, t):
        u0, v0, u1, v1 = self.uv_rect
        return u0 + np.asarray(s) * (u1 - u0), v0 + np.asarray(t) * (v1 - v0)

    def inside(self, s, t) -> np.ndarray:
        s, t = np.asarray(s), np.asarray(t)
        ok = np.zeros(np.broadcast(s, t).shape, dtype=bool)
        for s0, s1, t0, t1 in self.cells:
            ok |= (s >= s0) & (s <= s1) & (t >= t0) & (t <= t1)
        return ok


def quad(name, component, origin, edge_s, edge_t, cells=None) -> Chart:
    return Chart(name, component, np.asarray(origin, float), np.asarray(edge_s, float), np.asarray(edge_t, float),
                 cells or [(0.0, 1.0, 0.0, 1.0)])


def wall_cells(width: float, height: float, holes: list[tuple[float, float, float, float]]):
    """Cells of a width x height rectangle minus axis-aligned holes (x0, x1, z0, z1), as a grid."""
    xs = sorted({0.0, width, *[h[0] for h in holes], *[h[1] for h in holes]})
    zs = sorted({0.0, height, *[h[2] for h in holes], *[h[3] for h in holes]})
    cells = []
    for xa, xb in zip(xs[:-1], xs[1:]):
        for za, zb in zip(zs[:-1], zs[1:]):
            cx, cz = 0.5 * (xa + xb), 0.5 * (za + zb)
            if any(h[0] < cx < h[1] and h[2] < cz < h[3] for h in holes):
                continue
            cells.append((xa / width, xb / width, za / height, zb / height))
    return cells


def pack_atlas(charts: list[Chart], gutter_texels: int = 8, resolution: int = 2048):
    """Shelf-pack charts at one texel density (largest first); sets each chart's uv_rect.

    Returns the metres per texel reached. A binary search on the density finds the largest
    scale at which every chart fits in the unit square with `gutter_texels` between charts.
    """
    order = sorted(charts, key=lambda c: -c.size[1])
    gutter = gutter_texels / resolution

    def layout(scale):
        x = y = shelf = 0.0
        rects = {}
        for c in order:
            w, h = c.size[0] * scale, c.size[1] * scale
            if x + w + gutter > 1.0:
                x, y, shelf = 0.0, y + shelf + gutter, 0.0
            if y + h + gutter > 1.0 or w + 2 * gutter > 1.0:
                return None
            rects[c.name] = (x + gutter, y + gutter, x + gutter + w, y + gutter + h)
            x += w + gutter
            shelf = max(shelf, h)
        return rects

    lo, hi = 1e-6, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if layout(mid) else (lo, mid)
    rects = layout(lo)
    for c in charts:
        # snap to whole texels so that texel centres fall at predictable chart parameters
        u0, v0, u1, v1 = (np.floor(np.array(rects[c.name]) * resolution) / resolution).tolist()
        c.uv_rect = (u0, v0, u1, v1)
    return 1.0 / (lo * resolution)


def build_mesh(charts: list[Chart]):
    """Triangles of every cell: vertices, faces, per-vertex UVs, per-face component and chart index."""
    vertices, uvs, faces, comp, chart_idx = [], [], [], [], []
    for ci, c in enumerate(charts):
        for s0, s1, t0, t1 in c.cells:
            base = len(vertices)
            corners = [(s0, t0), (s1, t0), (s1, t1), (s0, t1)]
            for s, t in corners:
                vertices.append(c.point(s, t))
                uvs.append(c.uv(s, t))
            # counter-clockwise seen from the chart's normal side
            faces += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
            comp += [c.component] * 2
            chart_idx += [ci] * 2
    return (np.array(vertices), np.array(faces, dtype=np.int64), np.array(uvs), np.array(comp),
            np.array(chart_idx))


def write_obj(path: Path, charts: list[Chart]):
    """OBJ with one group and one material per component, UVs per vertex (written in a fixed order)."""
    vertices, faces, uvs, comp, _ = build_mesh(charts)
    lines = ["# Thermal Twin sample scene (generated; see generate.py)", f"mtllib {path.with_suffix('.mtl').name}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"vt {u:.8f} {v:.8f}" for u, v in uvs]
    normals = {}
    for c in charts:
        normals.setdefault(c.component, c.normal)
    components = list(dict.fromkeys(comp.tolist()))
    for name in components:
        lines += [f"g {name}", f"usemtl {name}"]
        for f in faces[comp == name]:
            a, b, c_ = (int(i) + 1 for i in f)
            lines.append(f"f {a}/{a} {b}/{b} {c_}/{c_}")
    path.write_text("\n".join(lines) + "\n")
    mtl = []
    for i, name in enumerate(components):
        rng = np.random.default_rng(i)
        r, g, b = rng.uniform(0.3, 0.9, 3)
        mtl += [f"newmtl {name}", f"Kd {r:.3f} {g:.3f} {b:.3f}", ""]
    path.with_suffix(".mtl").write_text("\n".join(mtl))


def write_ply_without_uv(path: Path, charts: list[Chart]):
    import trimesh

    vertices, faces, _, _, _ = build_mesh(charts)
    mesh = trimesh.Trimesh(vertices, faces, process=True)  # merges duplicate vertices: no UVs to keep
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary"))


class Renderer:
    """Ray-cast renderer of an analytic temperature field (trimesh + embree)."""

    def __init__(self, charts: list[Chart], temperature, sky_c: float):
        import trimesh

        self.charts = charts
        vertices, faces, _, comp, chart_idx = build_mesh(charts)
        self.mesh = trimesh.Trimesh(vertices, faces, process=False)
        self.face_component = comp
        self.face_chart = chart_idx
        self.temperature = temperature
        self.sky_c = sky_c
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector
        except ImportError:  # embreex missing: trimesh's own (slower) intersector
            from trimesh.ray.ray_triangle import RayMeshIntersector
        self.intersector = RayMeshIntersector(self.mesh)
        self._rays = {}  # (camera, dx, dy): camera-frame rays of every pixel (undistortion is the slow part)

    def camera_rays(self, camera, dx: float, dy: float) -> np.ndarray:
        """(H*W, 3) rays through the pixel points (col + dx, row + dy), COLMAP pixels, row-major."""
        key = (camera.model, camera.width, camera.height, tuple(camera.params), dx, dy)
        if key not in self._rays:
            cols, rows = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
            self._rays[key] = camera.ray_from_img(np.column_stack([cols.ravel() + dx, rows.ravel() + dy]))
        return self._rays[key]

    def cast(self, origins, directions):
        """First hits: (hit mask, locations (N, 3), face index)."""
        n = len(directions)
        tri, ray, loc = self.intersector.intersects_id(origins, directions, multiple_hits=False,
                                                        return_locations=True)
        hit = np.zeros(n, dtype=bool)
        hit[ray] = True
        locations = np.full((n, 3), np.nan)
        locations[ray] = loc
        face = np.full(n, -1, dtype=np.int64)
        face[ray] = tri
        return hit, locations, face

    def render(self, camera, thermal_from_world, extra=None, supersample=2):
        """Temperature image (H, W) float64: mean of supersample^2 rays per pixel."""
        h, w = camera.height, camera.width
        offsets = (np.arange(supersample) + 0.5) / supersample
        acc = np.zeros(h * w)
        world_from_cam = thermal_from_world.inverse()
        centre = world_from_cam.translation
        for dy in offsets:
            for dx in offsets:
                dirs = self.camera_rays(camera, dx, dy) @ world_from_cam.rotation.T
                valid = np.all(np.isfinite(dirs), axis=1)
                values = np.full(len(dirs), self.sky_c)
                hit, loc, face = self.cast(np.repeat(centre[None], valid.sum(), 0), dirs[valid])
                idx = np.flatnonzero(valid)[hit]
                values[idx] = self.temperature(loc[hit], self.face_component[face[hit]])
                if extra is not None:
                    values[idx] += extra(loc[hit], self.face_component[face[hit]])
                acc += values
        return (acc / supersample**2).reshape(h, w)

    def visible(self, points, centre, tolerance=1e-3):
        """Which points a camera at `centre` sees unoccluded (the first hit is the point itself)."""
        d = points - centre
        dist = np.linalg.norm(d, axis=1)
        hit, loc, _ = self.cast(np.repeat(centre[None], len(points), 0), d / dist[:, None])
        reached = np.linalg.norm(loc - centre, axis=1)
        return hit & (reached >= dist - tolerance)


def texel_positions(charts: list[Chart], resolution: int):
    """For every texel centre of the atlas: chart index (-1 outside), chart params (s, t), 3D point.

    Rows are in Blender order (row 0 at v = 0, the bottom of the picture).
    """
    centres = (np.arange(resolution) + 0.5) / resolution
    chart = np.full((resolution, resolution), -1, dtype=np.int64)
    s_all = np.full((resolution, resolution), np.nan)
    t_all = np.full((resolution, resolution), np.nan)
    for ci, c in enumerate(charts):
        u0, v0, u1, v1 = c.uv_rect
        cols = np.flatnonzero((centres >= u0) & (centres < u1))
        rows = np.flatnonzero((centres >= v0) & (centres < v1))
        if not len(cols) or not len(rows):
            continue
        s = (centres[cols] - u0) / (u1 - u0)
        t = (centres[rows] - v0) / (v1 - v0)
        ss, tt = np.meshgrid(s, t)
        ok = c.inside(ss, tt)
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        chart[rr[ok], cc[ok]] = ci
        s_all[rr[ok], cc[ok]] = ss[ok]
        t_all[rr[ok], cc[ok]] = tt[ok]
    points = np.full((resolution, resolution, 3), np.nan)
    for ci, c in enumerate(charts):
        m = chart == ci
        points[m] = c.point(s_all[m], t_all[m])
    return chart, s_all, t_all, points


def interior_mask(charts: list[Chart], chart, s, t, margin_m: float):
    """Texels at least margin_m from any component boundary or crease (all in the chart's metres)."""
    mask = np.zeros(chart.shape, dtype=bool)
    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    for ci, c in enumerate(charts):
        m = chart == ci
        if not m.any():
            continue
        ls, lt = c.size
        ok = np.ones(int(m.sum()), dtype=bool)
        for a in angles:
            ok &= c.inside(s[m] + margin_m * np.cos(a) / ls, t[m] + margin_m * np.sin(a) / lt)
        # the chart's own outline is always a component boundary or crease
        ok &= (s[m] * ls >= margin_m) & ((1 - s[m]) * ls >= margin_m) & (t[m] * lt >= margin_m) & (
            (1 - t[m]) * lt >= margin_m)
        mask[m] = ok
    return mask


def write_exr(path: Path, image: np.ndarray):
    import cv2

    img = np.ascontiguousarray(image.astype(np.float32))
    if not cv2.imwrite(str(path), img, [cv2.IMWRITE_EXR_TYPE, cv2.IMWRITE_EXR_TYPE_FLOAT,
                                        cv2.IMWRITE_EXR_COMPRESSION, cv2.IMWRITE_EXR_COMPRESSION_ZIP]):
        raise OSError(f"could not write {path}")


def write_png16(path: Path, counts: np.ndarray, compression: int = 9):
    """compression: zlib's level (PNG is lossless: the same counts at any level). 9 keeps the
    committed samples small; images nobody commits (made by the tests) take 1: on a noisy 640x512
    frame 0.05 s against 1.0 s, for a file 6 % larger."""
    import cv2

    if not cv2.imwrite(str(path), np.ascontiguousarray(counts.astype(np.uint16)),
                       [cv2.IMWRITE_PNG_COMPRESSION, compression]):
        raise OSError(f"could not write {path}")


def write_colmap(path: Path, camera, images: list[tuple[str, object]], points_xyz, points_rgb, observers,
                 keypoint_noise_px=0.0, seed=0):
    """A binary COLMAP model: one camera, images with their poses, points with tracks.

    observers[i] lists the image indices that see point i (ray-checked by the caller); their 2D
    observations are the exact projections through `camera` plus optional Gaussian noise.
    """
    import pycolmap

    rng = np.random.default_rng(seed)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(camera_id=1, model=camera.model, width=camera.width,
                                                    height=camera.height, params=list(camera.params)))
    per_image_xy = [[] for _ in images]
    per_image_pid = [[] for _ in images]
    for pi, obs in enumerate(observers):
        for ii in obs:
            xy = camera.img_from_cam(images[ii][1].apply(points_xyz[pi][None]))[0]
            per_image_xy[ii].append(xy + rng.normal(0, keypoint_noise_px, 2) if keypoint_noise_px else xy)
            per_image_pid[ii].append(pi)
    for ii, (name, pose) in enumerate(images):
        xy = np.array(per_image_xy[ii], dtype=np.float64).reshape(-1, 2)
        image = pycolmap.Image(name=name, keypoints=xy, camera_id=1, image_id=ii + 1)
        q = pose.quaternion_wxyz
        rigid = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([q[1], q[2], q[3], q[0]])), pose.translation)
        rec.add_image_with_trivial_frame(image, rigid)
    tracks = [pycolmap.Track() for _ in observers]
    for ii in range(len(images)):
        for k, pi in enumerate(per_image_pid[ii]):
            tracks[pi].add_element(ii + 1, k)
    for pi, track in enumerate(tracks):
        if track.length() >= 2:
            rec.add_point3D(points_xyz[pi], track, np.asarray(points_rgb[pi], dtype=np.uint8))
    rec.update_point_3d_errors()
    path.mkdir(parents=True, exist_ok=True)
    rec.write_binary(str(path))
    return rec


def surface_samples(charts: list[Chart], per_m2: float, rng):
    """Random points on the cells of every chart (for sparse COLMAP points and integration)."""
    pts, comps = [], []
    for c in charts:
        ls, lt = c.size
        for s0, s1, t0, t1 in c.cells:
            area = (s1 - s0) * ls * (t1 - t0) * lt
            n = rng.poisson(area * per_m2)
            s = rng.uniform(s0, s1, n)
            t = rng.uniform(t0, t1, n)
            pts.append(c.point(s, t))
            comps += [c.component] * n
    return np.concatenate(pts), np.array(comps)


def look_at(centre, target, up=(0.0, 0.0, 1.0)):
    """cam_from_world (COLMAP axes: x right, y down, z forward) of a camera at centre looking at target."""
    from thermal_twin.thermal_addon.base.conventions import Rigid3

    centre = np.asarray(centre, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rotation = np.stack([x, y, z])  # rows: camera axes in world coordinates
    return Rigid3(rotation, -rotation @ centre)


def sha256_of(paths) -> dict:
    return {str(p.name): hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


def dump_json(path: Path, data):
    """Written whole or not at all (generators of one scene may run in parallel, by views)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)
