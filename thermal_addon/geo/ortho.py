"""True orthophotos of a twin: each ground pixel of a north-up grid in the projected CRS takes the
texel of the highest surface above it (a vertical ray, cast with embree through the mesh in its
own reconstruction frame), so buildings stand where their footprint is, with no lean.

The grid is GDAL's: pixel (row, col) covers [west + col gsd, west + (col + 1) gsd) in easting and
(north - (row + 1) gsd, north - row gsd] in northing; its value is the surface at the pixel centre.
Coordinates stay in float64 until the rays are in the reconstruction frame (metres to kilometres
there), so a 5e6 m northing loses nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base.errors import InputError
from .georeference import Similarity

# What a mosaic holds at once, per pixel (write_ortho): temperature, views and source (float32
# each) and the surface height (float64), 20 bytes; the views' fill adds the continued surface
# (float64, 8), the index of each pixel it fills with its value and view (int64 and 2 float32, 16),
# its other work going by chunks of RAY_CHUNK pixels; then the false-colour picture (float64 RGB,
# 24), its BGRA stack before the cast (float64, 32) and after (uint8, 4), the seen mask (1) and the
# GeoTIFF's three float32 bands in memory before the COG copy (12): 117 bytes.
MOSAIC_BYTES_PER_PIXEL = 117
MEMORY_BUDGET = 4 << 30  # 4 GiB for the mosaic: about 50 million pixels (7,100 x 7,100)
MAX_PIXELS = MEMORY_BUDGET // MOSAIC_BYTES_PER_PIXEL
RAY_CHUNK = 1 << 20  # rays per embree call: bounds the memory of a large mosaic
ABOVE_M = 1.0  # the rays start this far above the highest vertex


@dataclass(frozen=True)
class Grid:
    west: float
    north: float
    gsd: float
    width: int
    height: int

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(west, south, east, north)."""
        return (self.west, self.north - self.height * self.gsd, self.west + self.width * self.gsd, self.north)

    def geotransform(self) -> tuple[float, ...]:
        """GDAL's six coefficients: x = c0 + col c1 + row c2, y = c3 + col c4 + row c5 (pixel corners)."""
        return (self.west, self.gsd, 0.0, self.north, 0.0, -self.gsd)

    def centres(self, rows: slice) -> tuple[np.ndarray, np.ndarray]:
        """Easting and northing of the pixel centres of `rows`, each (n_rows, width)."""
        r = np.arange(self.height)[rows]
        e = self.west + (np.arange(self.width) + 0.5) * self.gsd
        n = self.north - (r + 0.5) * self.gsd
        return np.broadcast_to(e, (len(r), self.width)), np.broadcast_to(n[:, None], (len(r), self.width))


def grid_for(bounds, gsd: float, path=None) -> Grid:
    """The grid covering bounds (west, south, east, north) at gsd, its corners on whole multiples of
    gsd (so mosaics of one site at one gsd line up pixel for pixel)."""
    if not (isinstance(gsd, (int, float)) and math.isfinite(gsd) and gsd > 0):
        raise InputError(f"--gsd must be a positive ground distance in the CRS's units, got {gsd!r}", path)
    west, south, east, north = (float(v) for v in bounds)
    if not all(math.isfinite(v) for v in (west, south, east, north)) or not (east > west and north > south):
        raise InputError(f"the bounds must be west,south,east,north with east > west and north > south, got "
                         f"{west},{south},{east},{north}", path)
    # in floats first: a tiny gsd or huge bounds overflow to inf, which math.floor cannot take
    columns, rows = (east - west) / gsd, (north - south) / gsd
    corners = (west / gsd, north / gsd)
    too_large = (f"an orthomosaic of {columns:.6g} x {rows:.6g} pixels at gsd {gsd} is too large: it needs about "
                 f"{MOSAIC_BYTES_PER_PIXEL} bytes a pixel, {columns * rows * MOSAIC_BYTES_PER_PIXEL / 2**30:.3g} GiB, "
                 f"and the budget is {MEMORY_BUDGET / 2**30:g} GiB (at most {MAX_PIXELS:,} pixels): give a larger "
                 "--gsd or smaller --bounds")
    if not (math.isfinite(columns) and math.isfinite(rows)) or columns * rows > MAX_PIXELS:
        raise InputError(too_large, path)
    if not all(math.isfinite(c) and abs(c) < 2**52 for c in corners):
        raise InputError(f"the bounds {west},{south},{east},{north} are too far from the CRS's origin for whole "
                         f"multiples of gsd {gsd}: give a larger --gsd", path)
    w0, n0 = math.floor(corners[0]) * gsd, math.ceil(corners[1]) * gsd
    width, height = math.ceil((east - w0) / gsd - 1e-9), math.ceil((n0 - south) / gsd - 1e-9)
    if width * height > MAX_PIXELS:
        raise InputError(too_large.replace(f"{columns:.6g} x {rows:.6g}", f"{width} x {height}"), path)
    return Grid(w0, n0, float(gsd), int(width), int(height))


def parse_bounds(text: str) -> tuple[float, float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4:
        raise InputError(f"--bounds takes west,south,east,north (four numbers in the CRS), got {text!r}")
    return values


def read_uv_mesh(path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(vertices, faces, uv per vertex or None) of a mesh file, its parts concatenated as they are.
    Not trimesh's force="mesh": that merges the parts' materials into one new atlas and moves the
    UVs into it, and the twin's textures are laid out on the file's own UVs."""
    import trimesh

    scene = trimesh.load(str(path), force="scene", process=False)
    vertices, faces, uvs = [], [], []
    offset = 0
    for part in scene.dump(concatenate=False):
        if not isinstance(part, trimesh.Trimesh) or not len(part.faces):
            continue
        uv = getattr(part.visual, "uv", None)
        vertices.append(np.asarray(part.vertices, np.float64))
        faces.append(np.asarray(part.faces, np.int64) + offset)
        uvs.append(None if uv is None or len(uv) != len(part.vertices) else np.asarray(uv, np.float64))
        offset += len(part.vertices)
    if not vertices:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), None
    uv = None if any(u is None for u in uvs) else np.concatenate(uvs)
    return np.concatenate(vertices), np.concatenate(faces), uv


def mesh_bounds(vertices: np.ndarray, transform: Similarity) -> tuple[float, float, float, float]:
    world = transform.apply(vertices)
    return (float(world[:, 0].min()), float(world[:, 1].min()), float(world[:, 0].max()), float(world[:, 1].max()))


DOWN_MIN = math.sin(math.radians(10.0))  # a corner ray this close to the horizon has no footprint


def footprint_corners(views, transform: Similarity, ground_height: float) -> np.ndarray:
    """Where the image corners of each view meet the horizontal plane at ground_height (CRS), (k, 2):
    the views' ground footprints (for a nadir or oblique flight; rays at or above the horizon
    have none)."""
    out = []
    for camera, thermal_from_world in views:
        xy = np.array([[0, 0], [camera.width, 0], [camera.width, camera.height], [0, camera.height]], np.float64)
        world_from_cam = thermal_from_world.inverse()
        d = camera.ray_from_img(xy) @ world_from_cam.rotation.T @ transform.rotation.T
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        origin = transform.apply(world_from_cam.translation[None])[0]
        down = np.isfinite(d).all(axis=1) & (d[:, 2] < -DOWN_MIN) & (origin[2] > ground_height)
        t = (ground_height - origin[2]) / d[down, 2]
        out.append(origin[:2] + t[:, None] * d[down, :2])
    return np.vstack(out) if out else np.zeros((0, 2))


def union_bounds(a, b) -> tuple[float, float, float, float]:
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


@dataclass
class Ortho:
    grid: Grid
    temperature: np.ndarray  # (height, width) float32, NaN: no surface, or a texel no view saw
    views: np.ndarray  # (height, width) float32 views per pixel, NaN where no data (the GeoTIFF's nodata)
    surface: np.ndarray  # (height, width) float64 height of the surface hit (CRS units), NaN where none
    # (height, width) float32: 0 where the twin's texel is the value, k >= 1 where view k (1-based,
    # in the order fill_from_views was given) is, NaN where no data; None before fill_from_views
    source: np.ndarray | None = None


def texel_of(uv: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) in Blender row order (row 0 at v = 0) of the texel whose square holds each uv."""
    h, w = size
    col = np.clip(np.floor(uv[:, 0] * w), 0, w - 1).astype(np.int64)
    row = np.clip(np.floor(uv[:, 1] * h), 0, h - 1).astype(np.int64)
    return row, col


def seen_texel_of(uv: np.ndarray, texture: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """texel_of, but where that texel holds no value, the nearest texel of the 3 x 3 around it that
    does (by the distance from uv to its centre). A bake samples a texel at its centre, so the
    texels along a UV chart's edge whose centre falls outside the chart hold nothing, while the
    surface under them is seen: without this every chart edge would be a line of no-data."""
    h, w = texture.shape
    row, col = texel_of(uv, texture.shape)
    empty = np.flatnonzero(~np.isfinite(texture[row, col]))
    if not len(empty):
        return row, col
    best = np.full(len(empty), np.inf)
    best_r, best_c = row[empty].copy(), col[empty].copy()
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            r = np.clip(row[empty] + dr, 0, h - 1)
            c = np.clip(col[empty] + dc, 0, w - 1)
            d = (uv[empty, 0] * w - (c + 0.5)) ** 2 + (uv[empty, 1] * h - (r + 0.5)) ** 2
            better = np.isfinite(texture[r, c]) & (d < best)
            best[better], best_r[better], best_c[better] = d[better], r[better], c[better]
    row, col = row.copy(), col.copy()
    row[empty], col[empty] = best_r, best_c
    return row, col


def orthophoto(rays, corner_uv: np.ndarray, transform: Similarity, grid: Grid,
               temperature: np.ndarray, views: np.ndarray, progress=None) -> Ortho:
    """Sample the twin's textures (Blender row order) straight down over the grid.

    rays: an edge_weights.SceneRays of the mesh (reconstruction frame); corner_uv (m, 3, 2): the UV
    of each corner of its triangles;
    transform: reconstruction -> CRS. The texel is the one the hit's UV falls in (no filtering:
    the mosaic holds the twin's own values, a texel of the twin larger than the gsd shows as a
    block, and texels no view saw stay no-data rather than being blended into their neighbours),
    or at a chart's edge its nearest seen neighbour (seen_texel_of)."""
    inverse_r = transform.rotation.T
    down_local = inverse_r @ np.array([0.0, 0.0, -1.0])
    top = float(np.max(transform.apply(rays.mesh.vertices)[:, 2])) + ABOVE_M
    out_t = np.full((grid.height, grid.width), np.nan, np.float32)
    out_v = np.full((grid.height, grid.width), np.nan, np.float32)
    out_z = np.full((grid.height, grid.width), np.nan, np.float64)
    rows_per_chunk = max(1, RAY_CHUNK // grid.width)
    for start in range(0, grid.height, rows_per_chunk):
        rows = slice(start, min(start + rows_per_chunk, grid.height))
        e, n = grid.centres(rows)
        world = np.stack([e.ravel(), n.ravel(), np.full(e.size, top)], axis=1)
        # local = R^T (world - t) / s, the centre subtracted in float64 before anything is rounded
        origins = (world - transform.translation) @ inverse_r.T / transform.scale
        hit, tri, bary = rays.first_hits(origins, np.broadcast_to(down_local, origins.shape).copy())
        corners = rays.mesh.faces[tri]
        r, c = seen_texel_of(np.einsum("kj,kjc->kc", bary, corner_uv[tri]), temperature)
        value = temperature[r, c]
        t_rows = np.full(e.size, np.nan, np.float32)
        v_rows = np.full(e.size, np.nan, np.float32)
        z_rows = np.full(e.size, np.nan)
        t_rows[hit] = value
        v_rows[hit] = np.where(np.isfinite(value), views[r, c], np.nan)  # one nodata for both bands
        z_rows[hit] = transform.apply(np.einsum("kj,kjc->kc", bary, rays.mesh.vertices[corners]))[:, 2]
        out_t[rows], out_v[rows], out_z[rows] = (a.reshape(-1, grid.width) for a in (t_rows, v_rows, z_rows))
        if progress is not None:
            progress(rows.stop, grid.height)
    return Ortho(grid, out_t, out_v, out_z)


def world_file(grid: Grid) -> str:
    """An ESRI world file (.pgw): pixel size, rotations, the centre of the top-left pixel."""
    g = grid.gsd
    return "\n".join(f"{v:.10f}" for v in (g, 0.0, 0.0, -g, grid.west + g / 2, grid.north - g / 2)) + "\n"


FILL_MAX_SIDE = 1024  # the surface's holes are filled on a grid at most this many cells a side
FILL_MARGIN_PX = 0.5  # a view gives the points up to its outermost pixels' centres (its own values, not extrapolated)


def filled_surface(surface: np.ndarray, max_side: int = FILL_MAX_SIDE) -> np.ndarray:
    """The surface heights (CRS) with every NaN filled, where the twin's own height stays: a hole
    in the twin linearly across from its rims, beyond the twin's edge the height of the nearest
    edge (no slope extrapolated off a rim into the unknown). The ground a view's pixel is taken
    through where the twin has no triangle: a hole in a slope lies on the slope, not on a plane
    at one height.

    Worked on a grid of at most max_side cells a side (the mean of each block's heights), then
    brought back to the pixels bilinearly: the rims (known cells next to unknown ones) are
    triangulated (Delaunay) and each unknown cell inside them takes the height of the triangle
    over it (a vertical ray; linear, so exact for a plane), the others their nearest known cell."""
    import cv2

    have = np.isfinite(surface)
    if have.all() or not have.any():
        return surface.copy()
    h, w = surface.shape
    f = max(1, math.ceil(max(h, w) / max_side))
    rows, cols = math.ceil(h / f), math.ceil(w / f)
    padded = np.full((rows * f, cols * f), np.nan)
    padded[:h, :w] = surface
    blocks = padded.reshape(rows, f, cols, f)
    count = np.isfinite(blocks).sum(axis=(1, 3))
    with np.errstate(invalid="ignore"):
        coarse = np.nansum(blocks, axis=(1, 3)) / count
    hole = count == 0
    level = float(np.median(coarse[~hole]))  # heights about their median: float32 rays keep millimetres
    coarse = coarse - level
    if hole.any():
        coarse[hole] = _across_rims(coarse, hole)
        still = hole & ~np.isfinite(coarse)
        if still.any():
            coarse[still] = _nearest_known(coarse, still)
    if f > 1:
        # about block centres (cv2's resize maps pixel centres), then cut to the grid
        coarse = cv2.resize(coarse, (cols * f, rows * f), interpolation=cv2.INTER_LINEAR)[:h, :w]
    return np.where(have, surface, coarse + level)


def _across_rims(coarse: np.ndarray, hole: np.ndarray) -> np.ndarray:
    """The heights of the hole cells from the Delaunay triangles of the rim cells (NaN outside them)."""
    import cv2

    from ..bake.edge_weights import SceneRays
    from .terrain import delaunay

    known = (~hole).astype(np.uint8)
    inner = cv2.erode(known, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    r, c = np.nonzero(known.astype(bool) & ~inner.astype(bool))
    out = np.full(int(hole.sum()), np.nan)
    if len(r) < 3:
        return out
    xy = np.column_stack([c + 0.5, r + 0.5])
    faces = delaunay(xy)
    if not len(faces):
        return out  # the rim on one line
    rays = SceneRays(np.column_stack([xy, coarse[r, c]]), faces)
    hr, hc = np.nonzero(hole)
    top = float(np.max(np.abs(coarse[~hole]))) + 1.0
    origins = np.column_stack([hc + 0.5, hr + 0.5, np.full(len(hr), top)])
    down = np.broadcast_to([0.0, 0.0, -1.0], origins.shape)
    distance = rays.first_hit_distance(origins, down)
    hit = np.isfinite(distance)
    out[hit] = top - distance[hit]
    return out


def _nearest_known(coarse: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """The height of the nearest cell with a finite height, for each of `cells`."""
    import cv2

    known = np.isfinite(coarse)
    _, labels = cv2.distanceTransformWithLabels((~known).astype(np.uint8), cv2.DIST_L2, 5,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    lut = np.zeros(int(labels.max()) + 1)
    lut[labels[known]] = coarse[known]
    return lut[labels[cells]]


def _field_cos(camera) -> float:
    """The cosine of the widest angle between the optical axis and a ray through the frame's
    edge: a point beyond it is outside the view, whatever a distortion polynomial, which can
    fold far-off points back into the frame, says."""
    w, h = camera.width, camera.height
    edge = np.array([[x, y] for x in (0.0, w / 2, w) for y in (0.0, h / 2, h) if (x, y) != (w / 2, h / 2)])
    rays = camera.ray_from_img(edge)
    return float(np.nanmin(rays[:, 2]))


def fill_from_views(ortho: Ortho, rays, transform: Similarity, views, read_view, margin_px: float = FILL_MARGIN_PX,
                    progress=None) -> Ortho:
    """The mosaic with every pixel the twin left without a value (no triangle under it, or a
    texel no view saw) taken from the best view that sees it through the surface.

    The surface: the twin's where it has one, else filled_surface's continuation of it. views:
    [(camera, thermal_from_world)] in the reconstruction frame; read_view(k): view k's image in
    the twin's units, harmonised as the twin's samples were (its offset and shading removed),
    called once per view for every RAY_CHUNK pixels to fill (the memory of the work is bounded).
    A view sees a pixel's ground point when the point projects into its frame (margin_px inside
    the border) and no triangle of the twin lies between them or in front of its taps
    (_unmixed). The best view is the one whose
    ray to the point is nearest the vertical: a height error dz of the filled surface moves the
    sample by dz tan(angle) on the ground, so the most nadir view misplaces it least. The
    views band is 1 there, the source band the view's number (1-based)."""
    temperature, views_band = ortho.temperature.copy(), ortho.views.copy()
    source = np.where(np.isfinite(temperature), 0.0, np.nan).astype(np.float32)
    todo = np.flatnonzero(~np.isfinite(temperature).ravel())
    if not len(todo) or not len(views):
        return Ortho(ortho.grid, temperature, views_band, ortho.surface, source)
    height = filled_surface(ortho.surface).ravel()
    value = np.full(len(todo), np.nan, np.float32)
    chosen = np.full(len(todo), np.nan, np.float32)
    for start in range(0, len(todo), RAY_CHUNK):
        part = slice(start, min(start + RAY_CHUNK, len(todo)))
        value[part], chosen[part] = _best_view_values(ortho.grid, todo[part], height[todo[part]], rays, transform,
                                                      views, read_view, margin_px)
        if progress is not None:
            progress(part.stop, len(todo))
    flat_t, flat_v, flat_s = temperature.reshape(-1), views_band.reshape(-1), source.reshape(-1)
    got = np.isfinite(value)
    flat_t[todo[got]], flat_v[todo[got]], flat_s[todo[got]] = value[got], 1.0, chosen[got]
    return Ortho(ortho.grid, temperature, views_band, ortho.surface, source)


def _best_view_values(g: Grid, pixels: np.ndarray, height: np.ndarray, rays, transform: Similarity, views,
                      read_view, margin_px: float):
    """(value, 1-based view) of the best view at each of `pixels` (flat indices into the grid),
    whose surface heights are `height` (CRS); NaN where no view sees the point."""
    rows, cols = np.divmod(pixels, g.width)
    world = np.column_stack([g.west + (cols + 0.5) * g.gsd, g.north - (rows + 0.5) * g.gsd, height])
    inverse_r = transform.rotation.T
    local = (world - transform.translation) @ inverse_r.T / transform.scale
    up = inverse_r @ np.array([0.0, 0.0, 1.0])
    best = np.full(len(pixels), -np.inf)
    value = np.full(len(pixels), np.nan, np.float32)
    chosen = np.full(len(pixels), np.nan, np.float32)
    for k, (camera, cam_from_world) in enumerate(views):
        cam = cam_from_world.apply(local)
        depth = np.linalg.norm(cam, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            ahead = np.flatnonzero(cam[:, 2] / depth >= _field_cos(camera))
        xy = camera.img_from_cam(cam[ahead])
        inside = (np.isfinite(xy).all(axis=1) & (xy[:, 0] >= margin_px) & (xy[:, 1] >= margin_px)
                  & (xy[:, 0] <= camera.width - margin_px) & (xy[:, 1] <= camera.height - margin_px))
        at, xy = ahead[inside], xy[inside]
        to_cam = cam_from_world.centre - local[at]
        dist = np.linalg.norm(to_cam, axis=1)
        steep = (to_cam / dist[:, None]) @ up
        better = steep > best[at]
        at, xy, dist, steep = at[better], xy[better], dist[better], steep[better]
        if len(at):
            keep = _unmixed(camera, cam_from_world, rays, local[at], xy, dist)
            at, xy, steep = at[keep], xy[keep], steep[keep]
        if len(at):
            sample = _bilinear(read_view(k), xy)
            ok = np.isfinite(sample)
            at, sample, steep = at[ok], sample[ok], steep[ok]
            best[at], value[at], chosen[at] = steep, sample, k + 1
    return value, chosen


def _unmixed(camera, cam_from_world, rays, points: np.ndarray, xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Which points the view sees unmixed: neither the ray from the camera to the point nor those
    through its bilinear taps' corners (xy +- 1 px) meet the twin nearer than the point by more
    than the bake's depth jump (edge_weights.DEPTH_JUMP). The first is occlusion; the others keep
    a sample next to an occluder's silhouette from mixing the occluder in (the bake's edge
    weights do that for its own samples)."""
    from ..bake.edge_weights import DEPTH_JUMP

    centre = cam_from_world.centre
    world_from_cam = cam_from_world.rotation.T
    near = (1.0 - DEPTH_JUMP) * dist
    to_point = (points - centre) / dist[:, None]
    ok = rays.first_hit_distance(np.broadcast_to(centre, points.shape), to_point) >= near
    for dx, dy in ((-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)):
        tap = camera.ray_from_img(xy + (dx, dy)) @ world_from_cam.T
        ok &= ~(rays.first_hit_distance(np.broadcast_to(centre, tap.shape), tap) < near)
    return ok


def _bilinear(image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples of an image at COLMAP pixel coordinates (pixel centres at +0.5), the taps
    clamped to the frame; NaN where a tap is NaN."""
    h, w = image.shape
    fx, fy = xy[:, 0] - 0.5, xy[:, 1] - 0.5
    x0 = np.clip(np.floor(fx).astype(np.int64), 0, w - 2)
    y0 = np.clip(np.floor(fy).astype(np.int64), 0, h - 2)
    ax, ay = np.clip(fx - x0, 0.0, 1.0), np.clip(fy - y0, 0.0, 1.0)
    image = np.asarray(image, np.float64)
    top = image[y0, x0] * (1 - ax) + image[y0, x0 + 1] * ax
    bottom = image[y0 + 1, x0] * (1 - ax) + image[y0 + 1, x0 + 1] * ax
    return (top * (1 - ay) + bottom * ay).astype(np.float32)


def views_gsd(views, rays, scale: float) -> float | None:
    """The views' ground sampling distance in the CRS: the median over the views of each view's
    median pixel footprint on the twin (texel_size.pixel_footprint, the same measure
    resolution = "auto" sizes texels by) times the georeference's scale, to two significant
    figures (mosaics of one site at the default line up pixel for pixel). None: no view sees the
    twin."""
    from ..bake.texel_size import pixel_footprint

    sizes = [pixel_footprint(camera, pose, rays) for camera, pose in views]
    sizes = [s for s in sizes if s is not None and s > 0]
    if not sizes:
        return None
    gsd = float(np.median(sizes)) * scale
    return float(f"{gsd:.2g}")
