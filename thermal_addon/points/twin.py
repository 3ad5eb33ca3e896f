"""The projection engine on a point cloud: a view's samples at every point, without a mesh.

The samples are the projection engine's: the exact camera model at each point, the blend of the
view's prepared image (values times edge weights), decoded and fused by the same code as a mesh
bake. What a mesh gave, a cloud has to give itself:
- Visibility: the points are splatted into a per-view depth buffer, each as a disc of its local
  spacing (the distance to its nearest neighbours) seen from that view, at the quantised pixel
  radii SPLAT_RADII_PX (a min filter per radius; OpenCV's erode). A point is seen when it is no
  farther than that buffer at its pixel, within the depth a disc of its size spans on a surface
  seen at its incidence angle. A balcony in front of a wall covers the wall's pixels with nearer
  depths, so the wall behind it is hidden. That tolerance must allow for a flat disc's whole
  depth span at a grazing view, which lets the ground under a wall or a slab's underside pass
  for the near surface; so the points the buffer shows are then tested by exact rays (Surfels):
  every point with a plane is a disc in its tangent plane, and a ray from the camera centre to a
  point must meet no disc of another surface before it. A depth buffer of those oriented discs
  (the previous test) compares depths at pixel centres, and at a grazing view half a pixel is
  more depth along the ground than the few centimetres by which the ground under a wall lies
  behind the wall's face: 13 % of the never-seen points of the occluder test were painted, 0.47 %
  with the rays. What the rays need from the cloud: planes that do not straddle an edge
  (robust_planes: the plane most of the neighbours lie on, not the fit to all of them, which on a
  strip narrower than the neighbourhood tilts across it), a plane at the creases (crease_planes:
  a point at the foot of a wall takes the wall's plane or the ground's, whichever it lies on) and
  discs that close the holes of a cloud sampled at random (plane_radii: the DISC_RANK-th neighbour
  on the point's own plane, not among all its neighbours, which at a crease are half the other
  surface's).
  (A voxel ray march or a mesh reconstructed only for occlusion were the alternatives; the discs
  need nothing the cloud does not have, and the flat buffer also gives the edge weights, as a
  mesh's depth map does. Hidden point removal, Katz et al. 2007, as in Open3D, was measured on
  the occluder test too: see Surfels.)
- Normals: from the file, else the smallest principal axis of each point's NEIGHBOURS nearest
  points, then the plane most of them lie on (robust_planes: at an edge); their sign is voted
  by the views that see the point (a plane seen from one side).
- Neighbours: OpenCV's FLANN single k-d tree (exact, deterministic), so no SciPy in the extension.
"""

from __future__ import annotations

import numpy as np

from ..bake.edge_weights import weight_image
from ..bake.projection import blend, img_from_cam, prepared_image
from ..base.conventions import Rigid3
from ..camera.models import Camera

NEIGHBOURS = 12  # points of the local plane fit (normals) and of the spacing estimate (the first 4)
SPLAT_RADII_PX = (0, 1, 2, 3, 5, 8)  # disc radii a point is splatted at, rounded up to one of these
DEPTH_SLACK = 1e-3  # relative depth a point may lie behind the buffer (float32 depths, camera noise)
MAX_SLOPE = 4.0  # tan of the steepest incidence the depth tolerance allows for (76 deg)
# how far in front of a point the first disc on its ray may lie (surface_slack): NOISE_SIGMAS times
# the cloud's median noise about its planes (0 on a clean scan; a sparse COLMAP model's points
# scatter by decimetres), along the ray. A part of the point's spacing as well (5 % plus 2 % per
# unit of its incidence's tangent, for the normals' error) let the ground under the wall's and
# the block's faces through (the occluder test, discs to the 8th, planes that took any better
# candidate: 53 points painted with it, 24 without) and, with planes that do not straddle the
# edges, bought no seen pair there (71.07 % of the seen pairs sampled with it and without) and
# 0.5 % of the tiny cube's points (87.1 % seen with it, 86.6 % without).
NOISE_SIGMAS = 10.0
RAY_SLACK = 1e-5  # relative: embree's float32 depths (scene coordinates relative to its corner)
# a point whose neighbours lie farther than this (RMS, in spacings, plus NOISE_TRUST times the
# cloud's noise: a noisy cloud's every plane is that rough) from its fitted plane (at a crease or
# an edge: a plane fit across two surfaces) has no plane of its own; it takes the plane of a
# neighbour it lies on (crease_planes), else it is no occluder and gets the widest slack.
NORMAL_TRUST = 0.3
NOISE_TRUST = 2.0
# a crease point takes a neighbour's plane only when it lies within INHERIT_TRUST spacings of it
# (plus the noise's share): at the facade's eave the soffit's first row lies 1.7 cm (0.2 spacings)
# off the roof's plane, and with the roof's plane it was painted by the views above the roof
INHERIT_TRUST = 0.1
# a disc hides a point unless the point lies on its plane (within that trust) facing within
# SAME_SURFACE_DEG of it: its own surface, met first along a grazing ray by the normals' error
# (3 % of the seen pairs of the occluder test were lost so); the ray goes on past at most
# SURFACE_PASSES of them. Not 30: the facade's soffit and roof meet at 29 degrees, and the views
# from above read the soffit's first rows through the roof
SAME_SURFACE_DEG = 15.0
SURFACE_PASSES = 8
# each point's plane for the discs: of its given plane (the fit to all its neighbours, or the
# file's) and those through it and two of its ROBUST_PAIRS nearest, the one with the most of its
# neighbours within ROBUST_TRUST spacings (plus NOISE_TRUST times the noise), when it holds
# ROBUST_GAIN more of them than the given one (robust_planes). On the occluder test's strips
# 0.2 m wide (the slab's sides, the wall's ends and top) 56 to 73 % of the points had a plane
# within 10 degrees of their face, 94 to 97 % now (84 % at most with NORMAL_TRUST's 0.3 as the
# inliers' band: a point 1 cm below an edge lies within it of the top's plane). A plane tilted at
# an edge stands its disc across the other face: the tiny cube's 797 sparse COLMAP points were
# 77.4 % seen with discs to the 8th and the fits to all neighbours, 85.8 % with these planes.
# The gain: any plane with more inliers (gain 1) costs the real survey's sparse points, which
# scatter by decimetres, 0.5 % of their seen observations (97.7 % against 98.2 %); 3: 0.05 %.
ROBUST_TRUST = 0.05
ROBUST_GAIN = 3
ROBUST_PAIRS = 8  # 28 candidate planes
# the rays' discs reach the DISC_RANK-th neighbour on their own plane: a cloud sampled at random
# has holes past the 4th. The occluder test's never-seen points painted (tests/test_hostile_inputs
# .py, with these planes): 0.73 % at 6, 0.47 % at 8 (0.47 to 0.53 % on three other samplings of
# the scene). Their cost: past a surface's edge they reach as far, over what lies beyond: the
# tiny cube's points are 86.8 % seen at 6, 85.8 % at 8 (test_points asks for 80 %), the real
# survey's sparse observations 98.4 % and 98.1 % (test_points: 97 %); on the facade cloud the
# rims of the recessed windows and the door are lost. (With planes that took any better
# candidate and a slack of the spacing: 2.98 % painted at 4, 1.48 % at 6, 1.25 % at 8, 1.13 %
# at 12. Fans of triangles to the neighbours sorted by angle, which stop at an edge's last
# points, were measured too: with discs to the 4th, 2.37 % painted; alone they leave a random
# cloud's wider gaps open, 3.4 % of a plane's area.)
DISC_RANK = 8
# each disc a hexagon around it (4 triangles); a square (2) builds and casts faster but reaches
# 41 % past the disc at its corners (occluder test, discs to the 8th, same-surface rule at 30: 0.59 %
# painted, 70.2 % of the seen pairs sampled, against 0.85 % and 70.5 %)
DISC_SIDES = 6


def neighbours(points: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(distances (n, k), indices (n, k)) of each point's k nearest other points."""
    import cv2

    data = np.ascontiguousarray(points - points.mean(axis=0), np.float32)
    k = int(min(k, len(points) - 1))
    if k < 1:
        return np.zeros((len(points), 0)), np.zeros((len(points), 0), np.int64)
    # FLANN's single k-d tree (KDTREE_SINGLE): exact with unlimited checks, and deterministic; the
    # randomised forest (KDTREE) picks other neighbours among equidistant ones from run to run
    index = cv2.flann_Index(data, {"algorithm": 4, "leaf_max_size": 10})
    idx, dist2 = index.knnSearch(data, k + 1, params={"checks": -1})  # -1: exact search
    return np.sqrt(np.maximum(dist2[:, 1:], 0)).astype(np.float64), idx[:, 1:].astype(np.int64)


def local_spacing(dist: np.ndarray) -> np.ndarray:
    """Each point's spacing: the mean distance to its 4 nearest neighbours (the disc it stands for)."""
    return dist[:, :4].mean(axis=1)


def splat_spacing(dist: np.ndarray) -> np.ndarray:
    """Each point's disc in the splat buffers: the distance to the farthest of its 4 nearest
    neighbours. On a grid that is its spacing; in a cloud sampled at random (a scan, a
    photogrammetry cloud) the mean spacing leaves one pixel in eight between discs open, and
    what lies behind a surface shows through its holes."""
    return dist[:, :4].max(axis=1)


def plane_normals(points: np.ndarray, idx: np.ndarray, rows=None) -> np.ndarray:
    """Unit normals (unsigned) of the neighbourhoods idx (one row of neighbour indices per point,
    of every point, or of the points `rows`): the smallest principal axis."""
    centre = points if rows is None else points[np.asarray(rows)]
    hood = points[idx] - centre[:, None, :]
    cov = np.einsum("nki,nkj->nij", hood, hood)
    _, vectors = np.linalg.eigh(cov)  # ascending eigenvalues
    return vectors[:, :, 0]


def roughness(points: np.ndarray, idx: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Each point's roughness: the RMS distance of its neighbours (idx) from its tangent plane (the
    cloud's noise there: a scanner's millimetres, a sparse model's decimetres)."""
    out = np.empty(len(points))
    for start in range(0, len(points), 1 << 18):  # in blocks: the neighbourhoods of a million points are 300 MB
        rows = slice(start, start + (1 << 18))
        hood = points[idx[rows]] - points[rows, None, :]
        out[rows] = np.sqrt(np.mean(np.einsum("nki,ni->nk", hood, normals[rows]) ** 2, axis=1))
    return out


def splat_depth(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, spacing: np.ndarray):
    """The view's depth buffer (H, W float64 distances, inf where no point), and per point its
    pixel (flat index, -1 outside the frame), COLMAP pixel coordinates and distance."""
    h, w = camera.height, camera.width
    x_cam = cam_from_world.apply(positions)
    n = len(positions)
    pixel = np.full(n, -1, np.int64)
    xy = np.full((n, 2), np.nan)
    dist = np.linalg.norm(positions - cam_from_world.centre, axis=1)
    front = np.flatnonzero(x_cam[:, 2] > 0)
    if front.size:  # pycolmap's compiled model where it has the camera's (10x numpy's, the same numbers)
        xy[front] = img_from_cam(camera, x_cam[front])
    inside = np.all(np.isfinite(xy), axis=1) & (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
    rows = np.flatnonzero(inside)
    col, row = np.floor(xy[rows, 0]).astype(np.int64), np.floor(xy[rows, 1]).astype(np.int64)
    pixel[rows] = row * w + col
    depth = np.full(h * w, np.inf, np.float32)
    if rows.size:
        import cv2

        f = float(np.mean(camera.focal))
        radius = spacing[rows] * f / dist[rows]
        level = np.searchsorted(np.asarray(SPLAT_RADII_PX, float), np.minimum(radius, SPLAT_RADII_PX[-1]) - 0.5)
        for k, r in enumerate(SPLAT_RADII_PX):
            sel = rows[level == k]
            if not sel.size:
                continue
            order = sel[np.argsort(-dist[sel])]  # farthest first: the nearest is written last
            layer = np.full(h * w, np.inf, np.float32)
            layer[pixel[order]] = dist[order]
            if r:
                disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                layer = cv2.erode(layer.reshape(h, w), disc, borderType=cv2.BORDER_CONSTANT,
                                  borderValue=float("inf")).ravel()
            np.minimum(depth, layer, out=depth)
    return depth.reshape(h, w).astype(np.float64), pixel, xy, dist


def fill_holes(depth: np.ndarray, radius: int = SPLAT_RADII_PX[-1]) -> np.ndarray:
    """The depth buffer with gaps between splats (narrower than a disc of `radius` px) filled by the
    nearest depth around them, and the cloud's outline kept (a morphological closing of the
    covered pixels): the edge weights then see the cloud's real depth edges, not its sampling."""
    import cv2

    covered = np.isfinite(depth).astype(np.uint8)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    closed = cv2.morphologyEx(covered, cv2.MORPH_CLOSE, disc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    gaps = (closed > 0) & (covered == 0)
    if not gaps.any():
        return depth
    nearest = cv2.erode(depth.astype(np.float32), disc, borderType=cv2.BORDER_CONSTANT, borderValue=float("inf"))
    out = depth.copy()
    out[gaps] = nearest[gaps]
    return out


def seen_in_buffer(depth: np.ndarray, pixel: np.ndarray, dist: np.ndarray, spacing: np.ndarray, f: float,
                   slope: np.ndarray | float = MAX_SLOPE) -> np.ndarray:
    """Which points the buffer shows: no farther than it at their pixel, within the depth a disc
    of (spacing + one pixel's footprint) spans at the given slope (tan of the incidence)."""
    out = np.zeros(len(pixel), bool)
    rows = np.flatnonzero(pixel >= 0)
    footprint = spacing[rows] + dist[rows] / f
    tolerance = footprint * (1.0 + np.minimum(np.asarray(slope, float)[rows] if np.ndim(slope) else slope,
                                              MAX_SLOPE)) + DEPTH_SLACK * dist[rows]
    out[rows] = dist[rows] <= depth.ravel()[pixel[rows]] + tolerance
    return out


def robust_planes(points: np.ndarray, idx: np.ndarray, normals: np.ndarray, trust: np.ndarray) -> np.ndarray:
    """Each point's plane among its neighbours (idx): of its given plane and those through it and
    two of its ROBUST_PAIRS nearest neighbours, the one with the most of them within `trust`,
    refitted to those, when it holds ROBUST_GAIN more than the given one (which stays otherwise).
    On a strip narrower than the neighbourhood (a slab's side, a wall's end) a fit to all the
    neighbours straddles the faces around it; on a noisy cloud it is the steadier fit."""
    out = np.array(normals, np.float64)
    k = min(ROBUST_PAIRS, idx.shape[1])
    if k < 2:
        return out
    i, j = np.triu_indices(k, 1)
    for start in range(0, len(points), 1 << 13):
        rows = slice(start, start + (1 << 13))
        hood = points[idx[rows]] - points[rows, None, :]
        a, b = hood[:, i], hood[:, j]
        cand = np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                         a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=2)  # np.cross: 3x slower here
        size2 = np.einsum("mpj,mpj->mp", cand, cand)
        r2 = np.einsum("mkj,mkj->mk", hood, hood)
        ok = size2 > 0.04 * r2[:, i] * r2[:, j]  # pairs at 12 degrees or more apart about the point
        cand = cand / np.sqrt(np.where(size2 > 0, size2, 1.0))[:, :, None]
        cand = np.concatenate([out[rows, None, :], cand], axis=1)
        ok = np.concatenate([np.ones((len(cand), 1), bool), ok], axis=1)
        off = np.abs(cand @ hood.transpose(0, 2, 1))
        inliers = off <= trust[rows, None, None]
        count = np.where(ok, inliers.sum(axis=2), -1)
        best = np.argmax(count, axis=1)
        # the given plane stays unless another holds ROBUST_GAIN more of the neighbours
        switch = np.flatnonzero(count[np.arange(len(cand)), best] >= count[:, 0] + ROBUST_GAIN)
        mask = inliers[switch, best[switch]]
        cov = (hood[switch] * mask[:, :, None]).transpose(0, 2, 1) @ hood[switch]
        _, vectors = np.linalg.eigh(cov)
        # two inliers span the plane with the point; fewer leave the candidate as it is
        out[start + switch] = np.where((mask.sum(axis=1) >= 2)[:, None], vectors[:, :, 0], cand[switch, best[switch]])
    return out


def crease_planes(points: np.ndarray, idx: np.ndarray, normals: np.ndarray, rough: np.ndarray,
                  trust: np.ndarray, accept: np.ndarray, passes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(normals, roughness) with each point beyond NORMAL_TRUST (a plane fit across a crease or an
    edge: neither surface's normal; beyond `trust`) given the plane of the trusted neighbour (idx)
    it lies on best, when it lies within `accept` of it (INHERIT_TRUST: stricter than the trust, so
    a point at a shallow crease waits for its own surface's plane rather than take the other's);
    its roughness is then its distance from that plane.
    A point at the foot of a wall lies on the wall's plane or the ground's, and its disc must stand
    in one of them: left out, it leaves the occluders a hole along every crease, through which the
    ground under a wall or a block shows. Later passes reach points whose neighbours were all at
    the crease."""
    normals, rough = np.array(normals, np.float64), np.array(rough, np.float64)
    for _ in range(passes):
        trusted = rough <= trust
        bad = np.flatnonzero(~trusted)
        for start in range(0, bad.size, 1 << 16):  # in blocks: (m, k, 3) neighbour normals
            rows = bad[start:start + (1 << 16)]
            hood = idx[rows]
            off = np.abs(np.einsum("mkj,mkj->mk", normals[hood], points[rows, None, :] - points[hood]))
            off[~trusted[hood]] = np.inf
            best = np.argmin(off, axis=1)
            dist = off[np.arange(rows.size), best]
            ok = dist <= accept[rows]
            normals[rows[ok]] = normals[hood[ok, best[ok]]]
            rough[rows[ok]] = dist[ok]
    return normals, rough


class Surfels:
    """The cloud as occluders: each point with a plane (roughness within its trust) a disc in its
    tangent plane (of plane_radii's radius; the DISC_SIDES polygon around it), cast against with
    embree from each camera centre (edge_weights.SceneRays). A point
    is hidden when a ray from the camera reaches a disc nearer than the point by more than its
    slack (surface_slack). Exact rays, not a depth buffer: a buffer compares depths at pixel
    centres, and at a grazing view half a pixel is decimetres of depth along the ground, more than
    the few centimetres by which the ground under a wall lies behind the wall's face. The discs are
    world-space, so one scene serves every view.
    Hidden point removal (Katz, Tal and Basri 2007; Open3D's hidden_point_removal: spherical
    flipping, then qhull's convex hull) was measured on the occluder test of
    tests/test_hostile_inputs.py, through scipy's qhull: its one radius parameter trades the
    seen points for the hidden ones, and at no radius does it come near these rays. Visibility
    alone, before edge weights: radius 10x the farthest point, 1.0 % of the never-seen points
    called seen, 41.5 % of the seen (view, point) pairs found; 100x, 4.6 % and 75.7 %; 1000x,
    62 % and 92 %. The rays: 0.56 % and 88.2 % (2.0 % and 87.8 % with the planes fitted to all the
    neighbours, discs to the 6th and a slack of the spacing). (Nor is Open3D among the
    extension's wheels.)"""

    def __init__(self, positions: np.ndarray, normals: np.ndarray, radius: np.ndarray, planar: np.ndarray,
                 trust: np.ndarray):
        from ..bake.edge_weights import SceneRays

        self.positions, self.normals = positions, np.asarray(normals, np.float64)
        self.planar, self.trust = np.asarray(planar, bool), np.asarray(trust, np.float64)
        self.owner = rows = np.flatnonzero(self.planar)  # the point of each disc (self.triangles each)
        n = self.normals[rows]
        # a tangent basis per disc: u across the axis least along the normal, v = n x u
        axis = np.zeros_like(n)
        axis[np.arange(len(n)), np.argmin(np.abs(n), axis=1)] = 1.0
        u = np.cross(n, axis)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        v = np.cross(n, u)
        sides = DISC_SIDES
        corner = radius[rows] / np.cos(np.pi / sides)  # the polygon around the disc, not inside it
        angles = np.arange(sides) * 2 * np.pi / sides
        vertices = (positions[rows, None, :] + corner[:, None, None]
                    * (np.cos(angles)[None, :, None] * u[:, None, :] + np.sin(angles)[None, :, None] * v[:, None, :]))
        fan = np.column_stack([np.zeros(sides - 2, int), np.arange(1, sides - 1), np.arange(2, sides)])
        faces = (fan[None] + sides * np.arange(len(rows))[:, None, None]).reshape(-1, 3)
        self.triangles = sides - 2  # per disc
        self.rays = SceneRays(vertices.reshape(-1, 3), faces) if len(rows) else None

    def same_surface(self, disc_points: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Whether each point lies on the disc of each disc point (pairwise): within the disc's
        trust of its plane and, for a point with a plane of its own, facing as it does (within
        SAME_SURFACE_DEG). A disc of the point's own surface, met first along the ray by the
        normals' error at a grazing view, does not hide it; the wall's face, whose plane the ground
        under the wall touches at the foot, faces another way and does."""
        n = self.normals[disc_points]
        off = np.abs(np.einsum("ij,ij->i", n, self.positions[points] - self.positions[disc_points]))
        facing = np.abs(np.einsum("ij,ij->i", n, self.normals[points])) >= np.cos(np.radians(SAME_SURFACE_DEG))
        return (off <= self.trust[disc_points]) & (facing | ~self.planar[points])

    def unblocked(self, centre: np.ndarray, rows: np.ndarray, dist: np.ndarray, slack: np.ndarray) -> np.ndarray:
        """Which points `rows`, at distances dist from centre, no disc hides by more than slack:
        the ray from the camera is followed past the discs of each point's own surface
        (same_surface), at most SURFACE_PASSES discs (a ray still on its own surface after those
        counts as reaching its point)."""
        out = np.ones(len(rows), bool)
        if self.rays is None or not len(rows):
            return out
        direction = (self.positions[rows] - centre) / dist[:, None]
        start = np.zeros(len(rows))
        todo = np.arange(len(rows))
        for _ in range(SURFACE_PASSES):
            # only hits nearer than the point's slack matter: embree looks no farther
            tri, far = self.rays.first_hits_within(centre + start[todo, None] * direction[todo], direction[todo],
                                                   dist[todo] - slack[todo] - start[todo])
            near = np.flatnonzero(tri >= 0)
            todo, reached, tri = todo[near], start[todo[near]] + far[near], tri[near]
            own = self.same_surface(self.owner[tri // self.triangles], rows[todo])
            out[todo[~own]] = False
            todo = todo[own]
            if not todo.size:
                break
            start[todo] = reached[own] + RAY_SLACK * dist[todo]  # on, just past the own surface's disc
        return out


def plane_radii(points: np.ndarray, idx: np.ndarray, normals: np.ndarray, spacing: np.ndarray,
                trust: np.ndarray) -> np.ndarray:
    """Each point's disc among the neighbours (idx) on its own plane (within `trust` of it): the
    distance to the DISC_RANK-th of them, or to the farthest when fewer lie there, and never less
    than spacing. At the foot of a wall a point's nearest neighbours are half the ground's, so
    the splat spacing shrinks the wall's discs there just where the ground under the wall must
    be covered by them."""
    out = np.array(spacing, np.float64)
    for start in range(0, len(points), 1 << 16):
        rows = slice(start, start + (1 << 16))
        hood = points[idx[rows]] - points[rows, None, :]
        dist = np.linalg.norm(hood, axis=2)
        off = np.abs(np.einsum("nkj,nj->nk", hood, normals[rows]))
        on = np.where(off <= trust[rows, None], dist, np.inf)
        on.sort(axis=1)
        ranked = on[:, min(DISC_RANK, on.shape[1]) - 1] if on.shape[1] else np.full(len(on), np.inf)
        farthest = np.max(np.where(np.isfinite(on), on, 0.0), axis=1, initial=0.0)
        out[rows] = np.maximum(np.where(np.isfinite(ranked), ranked, farthest), out[rows])
    return out


def occluders(points: np.ndarray, idx: np.ndarray, normals: np.ndarray, spacing: np.ndarray):
    """(normals with the crease points' planes, the cloud's noise, Surfels) of a cloud: its
    neighbours idx, (unsigned) normals and splat spacing."""
    rough = roughness(points, idx, normals)
    noise = float(np.median(rough))  # the cloud's noise about its planes, before the creases take theirs
    trust = NORMAL_TRUST * spacing + NOISE_TRUST * noise
    normals = robust_planes(points, idx, normals, ROBUST_TRUST * spacing + NOISE_TRUST * noise)
    rough = roughness(points, idx, normals)
    planes, rough = crease_planes(points, idx, normals, rough, trust, INHERIT_TRUST * spacing + NOISE_TRUST * noise)
    radii = plane_radii(points, idx, planes, spacing, trust)
    return planes, noise, Surfels(points, planes, radii, rough <= trust, trust)


def surface_slack(dist: np.ndarray, slope: np.ndarray, noise: float = 0.0) -> np.ndarray:
    """How far in front of a point the first disc on its ray may lie and the point still be seen:
    NOISE_SIGMAS times the cloud's noise about its planes along the ray (more at grazing
    incidence: slope, the tan of it), and float32's rounding of embree's depths (RAY_SLACK of the
    distance)."""
    tilt = np.minimum(slope, MAX_SLOPE)
    return NOISE_SIGMAS * noise * (1.0 + tilt) + RAY_SLACK * dist


def incidence(cam_from_world: Rigid3, positions: np.ndarray, normals: np.ndarray, dist: np.ndarray):
    """(cos, slope) per point: the cosine between its normal and the way to the camera, and the
    tan of the unsigned normal's incidence (capped where the view is edge-on)."""
    cos = np.einsum("ij,ij->i", cam_from_world.centre - positions, normals) / np.maximum(dist, 1e-12)
    c = np.abs(cos)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.sqrt(np.maximum(1.0 - c * c, 0.0)) / np.maximum(c, 1e-6)
    return cos, slope


def visible(camera: Camera, cam_from_world: Rigid3, positions, normals, spacing, noise: float = 0.0,
            surfels: Surfels | None = None):
    """(seen, cos, depth buffer, xy) of one view: the points the flat splat buffer shows and, with
    surfels, no disc hides along the ray from the camera (normals unsigned: their incidence sizes
    the tolerances; a point without a plane of its own takes the widest)."""
    depth, pixel, xy, dist = splat_depth(camera, cam_from_world, positions, spacing)
    cos, slope = incidence(cam_from_world, positions, normals, dist)
    seen = seen_in_buffer(depth, pixel, dist, spacing, float(np.mean(camera.focal)), slope)
    if surfels is not None:
        rows = np.flatnonzero(seen)
        tilt = np.where(surfels.planar[rows], slope[rows], MAX_SLOPE)
        seen[rows] = surfels.unblocked(cam_from_world.centre, rows, dist[rows],
                                       surface_slack(dist[rows], tilt, noise))
    return seen, cos, depth, xy


def orient_normals(normals: np.ndarray, votes: np.ndarray) -> np.ndarray:
    """Flip each normal whose views voted for its other side (votes: sum over the views that see
    the point of sign(normal . towards the camera))."""
    return np.where((votes < 0)[:, None], -normals, normals)


def view_votes(camera: Camera, cam_from_world: Rigid3, positions, normals, spacing,
               noise: float = 0.0, surfels: Surfels | None = None) -> np.ndarray:
    """+1 / -1 per point this view sees (normals: unsigned, as estimated), 0 elsewhere."""
    seen, cos = visible(camera, cam_from_world, positions, normals, spacing, noise, surfels)[:2]
    return np.where(seen, np.sign(cos), 0).astype(np.int8)


def project_points(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, normals: np.ndarray,
                   spacing: np.ndarray, values: np.ndarray, edge_margin_px: float, lookup: str = "linear",
                   noise: float = 0.0, surfels: Surfels | None = None):
    """(N, 4) what a CameraLight bake of this view would write per point (the projection
    engine's layout: R, G, B of the prepared image's blend where the view sees the point's front
    inside the frame, else 0), and the view's splat depth buffer."""
    n = len(positions)
    px = np.zeros((n, 4), np.float64)
    px[:, 3] = 1.0
    seen, cos, depth, xy = visible(camera, cam_from_world, positions, normals, spacing, noise, surfels)
    cand = np.flatnonzero(seen & (cos > 0))
    if cand.size:
        weights = weight_image(fill_holes(depth), edge_margin_px)
        rgb = blend(prepared_image(values, weights), xy[cand], lookup)
        lit = rgb[:, 2] > 0
        px[cand[lit], :3] = rgb[lit]
    return px, depth


def point_picture(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, colours: np.ndarray,
                  background: int = 255, gap_px: int = 3) -> np.ndarray:
    """(H, W, 3) uint8 picture of the cloud from a camera: the nearest point at each pixel in its
    colour (uint8 (n, 3)); gaps between points narrower than gap_px are painted in from around
    them (OpenCV's inpainting), the background stays."""
    import cv2

    h, w = camera.height, camera.width
    _, pixel, _, dist = splat_depth(camera, cam_from_world, positions, np.zeros(len(positions)))
    rows = np.flatnonzero(pixel >= 0)
    order = rows[np.argsort(-dist[rows])]  # far to near: the nearest is written last
    img = np.full((h * w, 3), background, np.uint8)
    covered = np.zeros(h * w, np.uint8)
    img[pixel[order]] = colours[order]
    covered[pixel[order]] = 1
    img, covered = img.reshape(h, w, 3), covered.reshape(h, w)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap_px + 1, 2 * gap_px + 1))
    gaps = (cv2.morphologyEx(covered, cv2.MORPH_CLOSE, disc) > 0) & (covered == 0)
    if gaps.any():
        img = cv2.inpaint(img, gaps.astype(np.uint8), gap_px, cv2.INPAINT_TELEA)
    return img


def points_in_view(camera: Camera, cam_from_world: Rigid3, positions: np.ndarray, spacing: np.ndarray,
                   *values: np.ndarray) -> list[np.ndarray]:
    """Per array of point values, an (H, W) float64 image: the mean value of the points the view
    sees at each pixel (the splat buffer's visibility, at any incidence: no normals needed), NaN
    where it sees none with a value. One splat buffer serves every array."""
    h, w = camera.height, camera.width
    depth, pixel, _, dist = splat_depth(camera, cam_from_world, positions, spacing)
    seen = seen_in_buffer(depth, pixel, dist, spacing, float(np.mean(camera.focal)))
    images = []
    for v in values:
        use = seen & np.isfinite(v)
        total = np.bincount(pixel[use], np.asarray(v, np.float64)[use], minlength=h * w)
        count = np.bincount(pixel[use], minlength=h * w)
        with np.errstate(invalid="ignore", divide="ignore"):
            images.append(np.where(count > 0, total / count, np.nan).reshape(h, w))
    return images
