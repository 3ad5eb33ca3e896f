"""A dense 2.5D surface (a DSM at the ground sampling distance) from the thermal frames themselves.

The sparse terrain (terrain.py) is a Delaunay mesh over ~10,000 SfM points: between them it is
flat, so tree crowns, crop rows and building edges come out as stripes and dipoles in the
held-out residuals (issue #34). Here neighbouring frames are matched densely:

1. pairs: each frame with its nearest neighbours whose baseline is 8 to 35 % of the flight
   height (a nadir flight: enough parallax, most of the frame shared);
2. each pair rectified through the exact camera models (every rectified pixel's ray back
   through pycolmap's model, distortion included, to the source pixel: no OpenCV distortion
   approximation), the rectification's axes from the baseline (Fusiello's construction);
3. OpenCV's StereoSGBM on the rectified 8-bit pictures init makes for the SfM
   (`equalised_for_features`), its disparity range from the sparse points seen through the
   rectification; every valid disparity triangulated exactly (the rectified frames share
   their focal length and rows, so depth = f * baseline / disparity);
4. the points of every pair binned into a heightfield over the terrain's best-fit plane, one
   cell per ground sampling distance; per cell the median over the pairs, and the number of
   pairs within one disparity step of it (the consistency count);
5. cells seen consistently by fewer than `min_pairs` pairs take the sparse terrain's height
   (the prior and the fallback); the heightfield is meshed over the terrain's footprint, two
   triangles per cell, with UVs turned to the footprint as the terrain's are.

Pure core: numpy, OpenCV, pycolmap (through camera.models), trimesh for the prior's heights.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..base.errors import InputError

MIN_BASE_RATIO = 0.08  # baseline / height: below, a disparity step is more than ~1.5 % of the depth
MAX_BASE_RATIO = 0.35  # above, the frames share too little and look too differently at the ground
NEIGHBOURS = 3  # pairs per frame (each unordered pair once)
MIN_PAIRS = 2  # a cell's dense height needs this many pairs agreeing, else the prior's


@dataclass
class DenseSurface:
    """The heightfield over the terrain's plane and how it was made."""

    centre: np.ndarray  # (3,) the plane's origin
    axes: np.ndarray  # (3, 3) rows u, v, normal (towards the cameras)
    origin: np.ndarray  # (2,) plane (u, v) of cell [0, 0]'s centre
    cell: float  # cell side, reconstruction units (the ground sampling distance)
    height: np.ndarray  # (rows, cols) along the normal; NaN outside the terrain's footprint
    prior: np.ndarray  # (rows, cols) the sparse terrain's height
    dense: np.ndarray  # (rows, cols) the pairs' median (NaN where no pair saw the cell)
    count: np.ndarray  # (rows, cols) pairs within the tolerance of the median
    tolerance: float  # heights within this of the median count as agreeing
    pairs: list = field(default_factory=list)  # (name1, name2, points)
    min_pairs: int = MIN_PAIRS  # agreeing pairs a cell's dense height needed

    @property
    def used(self) -> np.ndarray:
        """Cells whose height is the dense one (not the prior's)."""
        return np.isfinite(self.height) & np.isfinite(self.dense) & (self.count >= self.min_pairs)

    def world(self, rows, cols, heights) -> np.ndarray:
        u = self.origin[0] + np.asarray(cols, np.float64) * self.cell
        v = self.origin[1] + np.asarray(rows, np.float64) * self.cell
        return self.centre + np.stack([u, v, np.asarray(heights, np.float64)], axis=-1) @ self.axes

    def height_at(self, xyz, grid=None) -> tuple[np.ndarray, np.ndarray]:
        """A grid's height (default the surface's; bilinear) under world points, and the points'
        own heights over the plane: (surface, point)."""
        local = (np.asarray(xyz, np.float64) - self.centre) @ self.axes.T
        c = (local[:, 0] - self.origin[0]) / self.cell
        r = (local[:, 1] - self.origin[1]) / self.cell
        return _bilinear(self.height if grid is None else grid, r, c), local[:, 2]


def _bilinear(grid, r, c):
    rows, cols = grid.shape
    r0 = np.clip(np.floor(r).astype(np.int64), 0, rows - 2)
    c0 = np.clip(np.floor(c).astype(np.int64), 0, cols - 2)
    fr, fc = np.clip(r - r0, 0, 1), np.clip(c - c0, 0, 1)
    out = (grid[r0, c0] * (1 - fr) * (1 - fc) + grid[r0 + 1, c0] * fr * (1 - fc)
           + grid[r0, c0 + 1] * (1 - fr) * fc + grid[r0 + 1, c0 + 1] * fr * fc)
    inside = (r >= 0) & (r <= rows - 1) & (c >= 0) & (c <= cols - 1)
    return np.where(inside, out, np.nan)


@dataclass
class View:
    name: str
    camera: object  # camera.models.Camera
    cam_from_world: object  # base.conventions.Rigid3
    picture: np.ndarray  # (H, W) uint8


def choose_pairs(centres: np.ndarray, height: float, neighbours: int = NEIGHBOURS,
                 min_ratio: float = MIN_BASE_RATIO, max_ratio: float = MAX_BASE_RATIO) -> list[tuple[int, int]]:
    """Unordered pairs (i < j): each frame with its `neighbours` nearest frames whose baseline
    is between min_ratio and max_ratio of the flight height."""
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    pairs = set()
    for i in range(len(centres)):
        ok = np.flatnonzero((d[i] >= min_ratio * height) & (d[i] <= max_ratio * height))
        for j in ok[np.argsort(d[i, ok])][:neighbours]:
            pairs.add((min(i, int(j)), max(i, int(j))))
    return sorted(pairs)


@dataclass
class Rectified:
    """A pair in its common rectified frame: rect_from_world rows (x along the baseline),
    camera 1 at the origin, camera 2 at (baseline, 0, 0); both with focal f and centre (cx, cy)."""

    rotation: np.ndarray  # rect_from_world
    centre1: np.ndarray
    baseline: float
    f: float
    cx: float
    cy: float
    size: tuple[int, int]  # (width, height)

    def project(self, xyz, which: int) -> np.ndarray:
        local = (np.asarray(xyz, np.float64) - self.centre1) @ self.rotation.T
        if which == 2:
            local = local - np.array([self.baseline, 0.0, 0.0])
        return np.stack([self.f * local[:, 0] / local[:, 2] + self.cx, self.f * local[:, 1] / local[:, 2] + self.cy], 1)


def rectify(v1: View, v2: View, margin_px: int = 2) -> Rectified:
    """The common rectified frame of two views (Fusiello: x along the baseline, z the mean
    viewing direction made orthogonal to it), sized to hold both frames whole."""
    c1, c2 = v1.cam_from_world.centre, v2.cam_from_world.centre
    x = c2 - c1
    baseline = float(np.linalg.norm(x))
    x /= baseline
    z_mean = v1.cam_from_world.rotation[2] + v2.cam_from_world.rotation[2]
    y = np.cross(z_mean, x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    rotation = np.stack([x, y, z])
    f = float(np.mean([*v1.camera.focal, *v2.camera.focal]))
    # the frames' borders through the exact models into the rectified frame, at focal f
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for v in (v1, v2):
        w, h = v.camera.width, v.camera.height
        t = np.linspace(0, 1, 65)
        border = np.concatenate([np.stack([t * w, 0 * t], 1), np.stack([t * w, h + 0 * t], 1),
                                 np.stack([0 * t, t * h], 1), np.stack([w + 0 * t, t * h], 1)])
        ray = np.hstack([v.camera.cam_from_img(border), np.ones((len(border), 1))])
        ray = ray @ (rotation @ v.cam_from_world.rotation.T).T
        xy = f * ray[:, :2] / ray[:, 2:3]
        lo, hi = np.minimum(lo, np.nanmin(xy, axis=0)), np.maximum(hi, np.nanmax(xy, axis=0))
    size = tuple(int(np.ceil(s)) + 2 * margin_px for s in hi - lo)
    return Rectified(rotation, c1, baseline, f, float(margin_px - lo[0]), float(margin_px - lo[1]), size)


def _remap(view: View, rect: Rectified):
    """The view's picture in the rectified frame (bilinear), and the mask of pixels it covers."""
    import cv2

    w, h = rect.size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    ray = np.stack([(u - rect.cx) / rect.f, (v - rect.cy) / rect.f, np.ones_like(u)], -1).reshape(-1, 3)
    cam = ray @ (view.cam_from_world.rotation @ rect.rotation.T).T  # rect -> camera
    front = cam[:, 2] > 1e-9
    src = np.full((len(cam), 2), np.nan)
    src[front] = view.camera.img_from_cam(cam[front])
    src = src - 0.5  # COLMAP's pixel centres sit at +0.5, OpenCV's at 0
    inside = (np.isfinite(src).all(axis=1) & (src[:, 0] >= 0) & (src[:, 0] <= view.camera.width - 1)
              & (src[:, 1] >= 0) & (src[:, 1] <= view.camera.height - 1))
    src[~inside] = -10
    maps = src.reshape(h, w, 2).astype(np.float32)
    picture = cv2.remap(view.picture, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return picture, inside.reshape(h, w)


def pair_points(v1: View, v2: View, sparse_xyz: np.ndarray, block: int = 5, margin_disp: float = 8.0):
    """World points (N, 3) of one pair's dense matches; an empty array when the sparse points
    give no disparity range."""
    import cv2

    rect = rectify(v1, v2)
    left, in_left = _remap(v1, rect)
    right, in_right = _remap(v2, rect)
    # the disparity range from the sparse points both frames see
    p1, p2 = rect.project(sparse_xyz, 1), rect.project(sparse_xyz, 2)
    w, h = rect.size
    seen = ((p1[:, 0] >= 0) & (p1[:, 0] < w) & (p1[:, 1] >= 0) & (p1[:, 1] < h)
            & (p2[:, 0] >= 0) & (p2[:, 0] < w) & (p2[:, 1] >= 0) & (p2[:, 1] < h))
    if seen.sum() < 20:
        return np.empty((0, 3))
    disp = p1[seen, 0] - p2[seen, 0]
    lo = int(np.floor(np.percentile(disp, 0.5) - margin_disp))
    hi = int(np.ceil(np.percentile(disp, 99.5) + margin_disp))
    num = int(np.ceil((hi - lo) / 16.0) * 16)
    sgbm = cv2.StereoSGBM_create(minDisparity=lo, numDisparities=num, blockSize=block, P1=8 * block * block,
                                 P2=32 * block * block, disp12MaxDiff=1, uniquenessRatio=10,
                                 speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_HH)
    d = sgbm.compute(left, right).astype(np.float64) / 16.0
    vv, uu = np.nonzero(d > lo - 0.5)
    d = d[vv, uu]
    ur = np.rint(uu - d).astype(np.int64)
    ok = in_left[vv, uu] & (ur >= 0) & (ur < w) & (d > 0)
    ok[ok] &= in_right[vv[ok], ur[ok]]
    # away from the frames' borders, where the window straddles the black outside
    inner = cv2.erode(in_left.astype(np.uint8), np.ones((block + 2, block + 2), np.uint8)) > 0
    ok &= inner[vv, uu]
    vv, uu, d = vv[ok], uu[ok], d[ok]
    depth = rect.f * rect.baseline / d
    local = np.stack([(uu - rect.cx) * depth / rect.f, (vv - rect.cy) * depth / rect.f, depth], 1)
    return rect.centre1 + local @ rect.rotation


def _median_by_cell(cells: np.ndarray, heights: np.ndarray, n_cells: int):
    """Per cell (of n_cells): the median of its heights, NaN where it has none."""
    order = np.lexsort((heights, cells))
    c, hs = cells[order], heights[order]
    starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
    counts = np.diff(np.r_[starts, len(c)])
    lo = hs[starts + (counts - 1) // 2]
    hi = hs[starts + counts // 2]
    median = np.full(n_cells, np.nan)
    median[c[starts]] = 0.5 * (lo + hi)
    return median


def fuse(pair_clouds: list[np.ndarray], centre, axes, origin, cell, shape, tolerance):
    """Per cell: the median over pairs of each pair's mean height there, and how many pairs lie
    within `tolerance` of it."""
    rows, cols = shape
    all_cells, all_h = [], []
    for xyz in pair_clouds:
        if not len(xyz):
            continue
        local = (xyz - centre) @ axes.T
        c = np.rint((local[:, 0] - origin[0]) / cell).astype(np.int64)
        r = np.rint((local[:, 1] - origin[1]) / cell).astype(np.int64)
        ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        idx = r[ok] * cols + c[ok]
        s = np.bincount(idx, local[ok, 2], minlength=rows * cols)
        n = np.bincount(idx, minlength=rows * cols)
        hit = np.flatnonzero(n)
        all_cells.append(hit)
        all_h.append(s[hit] / n[hit])
    if not all_cells:
        return np.full(shape, np.nan), np.zeros(shape, np.int64)
    cells, heights = np.concatenate(all_cells), np.concatenate(all_h)
    median = _median_by_cell(cells, heights, rows * cols)
    agree = np.abs(heights - median[cells]) <= tolerance
    count = np.bincount(cells[agree], minlength=rows * cols)
    return median.reshape(shape), count.reshape(shape)


def prior_heights(vertices, faces, centre, axes, origin, cell, shape):
    """The sparse terrain's height at every cell centre (NaN where it has no face): a ray along
    -normal from above the terrain through trimesh."""
    import trimesh

    rows, cols = shape
    mesh = trimesh.Trimesh(vertices=(np.asarray(vertices) - centre) @ axes.T, faces=faces, process=False)
    rr, cc = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    top = float(mesh.vertices[:, 2].max()) + 1.0
    origins = np.stack([origin[0] + cc.ravel() * cell, origin[1] + rr.ravel() * cell,
                        np.full(rr.size, top)], 1)
    directions = np.tile([0.0, 0.0, -1.0], (len(origins), 1))
    loc, ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    out = np.full(rows * cols, np.nan)
    out[ray] = loc[:, 2]
    return out.reshape(shape)


def dense_surface(model, pictures: dict, max_error_px: float = 2.0, min_track: int = 3,
                  neighbours: int = NEIGHBOURS, min_pairs: int = MIN_PAIRS, cell_factor: float = 1.0,
                  progress=None, terrain=None) -> DenseSurface:
    """The DSM of a COLMAP model (io.colmap.ColmapModel) from its frames' 8-bit pictures
    ({image name: (H, W) uint8}). terrain: (vertices, faces) of the prior, default the sparse
    terrain over the same reliable points init uses."""
    from .terrain import plane_frame, reliable_points, terrain_mesh

    say = progress or (lambda text: None)
    images = [im for im in model.images.values() if im.name in pictures]
    if len(images) < 2:
        raise InputError(f"a dense surface needs at least 2 registered frames with pictures, got {len(images)}")
    views = [View(im.name, model.cameras[im.camera_id], im.cam_from_world, pictures[im.name]) for im in images]
    centres = np.array([v.cam_from_world.centre for v in views])
    sparse = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths, max_error_px, min_track)
    if terrain is None:
        vertices, faces, _ = terrain_mesh(sparse, viewer=centres.mean(axis=0))
    else:
        vertices, faces = terrain
    centre, axes = plane_frame(np.unique(np.asarray(sparse, np.float64), axis=0), centres.mean(axis=0))
    # the ground sampling distance: each frame's median depth to its sparse points over its focal
    depths, gsds = [], []
    for v in views:
        z = v.cam_from_world.apply(sparse)[:, 2]
        z = np.median(z[z > 0])
        depths.append(z)
        gsds.append(z / np.mean(v.camera.focal))
    height, cell = float(np.median(depths)), float(np.median(gsds)) * cell_factor
    pairs = choose_pairs(centres, height, neighbours)
    if not pairs:
        raise InputError("no two frames are a usable stereo pair (baseline 8 to 35 % of the height)")
    clouds, record = [], []
    for k, (i, j) in enumerate(pairs):
        xyz = pair_points(views[i], views[j], sparse)
        clouds.append(xyz)
        record.append((views[i].name, views[j].name, len(xyz)))
        if (k + 1) * 4 // len(pairs) > k * 4 // len(pairs):  # at each quarter: the UI counts messages as stages
            say(f"dense surface: {k + 1} of {len(pairs)} stereo pairs matched ({sum(r[2] for r in record)} points)")
    plane = ((np.asarray(vertices) - centre) @ axes.T)[:, :2]
    lo, hi = plane.min(axis=0), plane.max(axis=0)
    shape = (int(np.floor((hi[1] - lo[1]) / cell)) + 1, int(np.floor((hi[0] - lo[0]) / cell)) + 1)
    # agreeing: within the height one disparity step makes at the typical pair
    base = np.median([np.linalg.norm(centres[i] - centres[j]) for i, j in pairs])
    tolerance = height * height / (np.mean([np.mean(v.camera.focal) for v in views]) * base)
    dense, count = fuse(clouds, centre, axes, lo, cell, shape, tolerance)
    prior = prior_heights(vertices, faces, centre, axes, lo, cell, shape)
    use = (count >= min_pairs) & np.isfinite(dense) & np.isfinite(prior)
    surface = np.where(use, dense, prior)
    surface = _despeckle(surface, use)
    say(f"dense surface: {shape[1]}x{shape[0]} cells of {cell:.4g} units, {use.sum()} of "
        f"{np.isfinite(prior).sum()} dense (>= {min_pairs} pairs within {tolerance:.3g}), the rest the sparse terrain")
    return DenseSurface(centre, axes, lo, cell, surface, prior, dense, count, tolerance, record, min_pairs)


def _despeckle(height, dense_mask):
    """A 3x3 median over the dense cells (the prior's are smooth already): single-cell spikes
    of a mismatch go, edges of more than a cell stay. NaN neighbours (outside the footprint) do
    not count: numpy's nanmedian, by a sort (NaN last) and the middle of each cell's valid
    values (the same values, 2.5 times faster on a million cells)."""
    rows, cols = height.shape
    pad = np.pad(height, 1, constant_values=np.nan)
    stack = np.sort(np.stack([pad[dr:dr + rows, dc:dc + cols] for dr in range(3) for dc in range(3)]), axis=0)
    n = np.isfinite(stack).sum(axis=0)
    lo = np.take_along_axis(stack, np.maximum(n - 1, 0)[None] // 2, axis=0)[0]
    hi = np.take_along_axis(stack, (n // 2)[None], axis=0)[0]
    med = np.where(n > 0, 0.5 * (lo + hi), np.nan)
    return np.where(dense_mask, med, height)


def surface_mesh(surface: DenseSurface):
    """(vertices, faces, uv) of the heightfield: a vertex per cell, two triangles per square of
    four cells inside the footprint, split along the diagonal of smaller height change (an edge
    of a roof along the diagonal stays sharp), UVs turned to the footprint as the terrain's."""
    from .terrain import footprint_uv

    h = surface.height
    rows, cols = h.shape
    valid = np.isfinite(h)
    index = np.full(h.shape, -1, np.int64)
    index[valid] = np.arange(valid.sum())
    rr, cc = np.nonzero(valid)
    vertices = surface.world(rr, cc, h[valid])
    a, b = index[:-1, :-1], index[:-1, 1:]
    c, d = index[1:, :-1], index[1:, 1:]
    quad = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0)
    ha, hb, hc, hd = h[:-1, :-1], h[:-1, 1:], h[1:, :-1], h[1:, 1:]
    main = np.abs(ha - hd) <= np.abs(hb - hc)  # split a-d, else b-c
    a, b, c, d, main = a[quad], b[quad], c[quad], d[quad], main[quad]
    # counter-clockwise seen from +normal: (u right, v up) a=(0,0) b=(1,0) c=(0,1) d=(1,1)
    t1 = np.where(main[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(main[:, None], np.stack([a, d, c], 1), np.stack([b, d, c], 1))
    faces = np.concatenate([t1, t2])
    plane = np.stack([surface.origin[0] + cc * surface.cell, surface.origin[1] + rr * surface.cell], 1)
    return vertices, faces, footprint_uv(plane, faces)


def model_pictures(model, images_folder: Path, progress=None) -> dict:
    """{model image name: 8-bit picture} of a model's frames, found in the folder by file stem
    as the bake pairs them (a model made from PNG copies of the R-JPEGs names them .png), and
    made as init makes them for the SfM (the decoded values equalised by rank: DJI raw counts
    give the picture degrees C would)."""
    from ..io.thermal_images import EXTENSIONS, read_thermal
    from .reconstruct import equalised_for_features

    files = {p.stem: p for p in Path(images_folder).iterdir() if p.is_file() and p.suffix.lower() in EXTENSIONS}
    out = {}
    for image in model.images.values():
        path = files.get(Path(image.name).stem)
        if path is not None:
            out[image.name] = equalised_for_features(read_thermal(path))
    if progress:
        progress(f"dense surface: {len(out)} pictures of {len(model.images)} frames")
    return out


def dsm_from_model(sparse: Path, images_folder: Path, path: Path, progress=None,
                   **options) -> tuple[Path, DenseSurface]:
    """The dense surface of a COLMAP model whose images are the thermal frames in images_folder,
    meshed (OBJ with UVs) into `path`; options go to dense_surface."""
    from ..io.colmap import read_model
    from .terrain import write_obj

    model = read_model(sparse)
    surface = dense_surface(model, model_pictures(model, images_folder, progress), progress=progress, **options)
    write_obj(path, *surface_mesh(surface), header="dense surface (DSM) from the thermal frames, the sparse "
                                                   "terrain where the matching is weak (Thermal Twin)")
    return path, surface
