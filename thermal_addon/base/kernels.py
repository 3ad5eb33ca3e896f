"""The per-texel loops compiled with numba: the projection engine's (projection.project_rows'
numpy passes fused into two loops over the texels), fusion's (Fusion.add) and the texel setup's
(texel_raster.py: the UV layout rasterised as Cycles' bake lays out its samples), run on every core.

numpy makes some fifty passes over a view's million texels, each through main memory; these loops
touch each texel once. For the two families of COLMAP models that thermal cameras use (the
perspective ones up to FULL_OPENCV, and the theta-polynomial fisheyes up to OPENCV_FISHEYE) the
camera model runs inside the loop (project_pass): pycolmap's model is a serial call that takes a
pass of its own over an array of camera-frame points gathered for it, a third of a view's time.
These are COLMAP's formulas written once more, on purpose, and tests/test_projection_kernels.py
holds them to pycolmap for every model they cover. Other models take pycolmap's model between
frame_pass and sample_pass (projection.img_from_cam). tests/test_projection_kernels.py and
tests/test_fusion.py hold each loop to its numpy passes. Importing this module imports numba;
compiled.py says whether it can, and the callers fall back to their numpy passes where it cannot.
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np

# what sample_pass says of each candidate
OUTSIDE = 0  # outside the frame, or no sensor data under it (B = 0)
SEEN = 1  # on the smooth surface the depth map interpolates
HIDDEN_BEHIND = 2  # behind that surface
ROUGH = 3  # not one smooth surface around it (an occlusion edge, a crease): an exact ray decides

# the camera models project_pass applies itself (projection.compiled_model gives their coefficients)
PERSPECTIVE = 1  # fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6: FULL_OPENCV, and its special cases
FISHEYE = 2  # fx, fy, cx, cy, k1, k2, k3, k4 on theta: OPENCV_FISHEYE, and its special cases
EPS = np.finfo(np.float64).eps  # as cameras.py: a fisheye point nearer the axis than this is on it


def _compiled(function=None, parallel=True, inline="never"):
    """numba.njit(parallel=parallel, cache=True, nogil=True, inline=inline; "always": numba's own
    inlining, for every helper called per pixel or texel: as calls they kept the parallel loops
    from scaling, project_pass on the facade's views at 2048^2 taking 42 ms on two threads against
    52 on one, and 27 ms on two inlined, the same numbers), with the compiled code cached apart for each name this
    file is imported under: numba's cache rebuilds a function's globals by importing the module it
    was compiled in, so a cache written as thermal_twin.thermal_addon.* (the tests) fails to load as
    thermal_addon.* (the CLI) or bl_ext.*.thermal_twin.* (Blender). numba picks the cache's place
    when it decorates, so its CACHE_DIR is set for that moment only (a folder numba cannot write
    falls through to its next place, or to compiling in each process). nogil: the loops touch no
    Python object, so the threads beside one (the scene build's main thread beside the weights',
    the outputs' beside the statistics') run Python meanwhile; the parallel loops still take
    compiled.KERNEL_LOCK, which the GIL no longer gives them for free."""
    if function is None:
        return lambda f: _compiled(f, parallel, inline)
    before = numba.config.CACHE_DIR
    base = Path(before) if before else Path(__file__).parent / "__pycache__"
    numba.config.CACHE_DIR = str(base / f"numba-{__name__}")
    try:
        return numba.njit(parallel=parallel, cache=True, nogil=True, inline=inline)(function)
    finally:
        numba.config.CACHE_DIR = before


@_compiled
def probe(out):
    """A parallel loop that proves numba can compile and run here (compiled.compiled_kernels)."""
    for i in numba.prange(out.size):
        out[i] = i


@_compiled(parallel=False, inline="always")
def _in_front(texels, r, rotation, translation, centre, box, has_box):
    """Texel row r (projection.texel_rows) in the camera frame: (x, y, z, n . (centre - x), whether
    the camera faces its front with it ahead and, with has_box, inside the field's box)."""
    px, py, pz = texels[0, r], texels[1, r], texels[2, r]
    front = centre[0] * texels[3, r] + centre[1] * texels[4, r] + centre[2] * texels[5, r] - texels[6, r]
    x = rotation[0, 0] * px + rotation[0, 1] * py + rotation[0, 2] * pz + translation[0]
    y = rotation[1, 0] * px + rotation[1, 1] * py + rotation[1, 2] * pz + translation[1]
    z = rotation[2, 0] * px + rotation[2, 1] * py + rotation[2, 2] * pz + translation[2]
    ok = front > 0 and z > 0
    if ok and has_box:
        ok = box[0] * z <= x <= box[1] * z and box[2] * z <= y <= box[3] * z
    return x, y, z, front, ok


@_compiled
def frame_pass(texels, rows, rotation, translation, centre, box, has_box, x_out, front_out, ok_out):
    """Per row of texels (projection.texel_rows): its camera-frame point, n . (centre - x), and
    whether the camera faces its front with it ahead and (has_box) inside the field's box."""
    for i in numba.prange(rows.size):
        x, y, z, front, ok = _in_front(texels, rows[i], rotation, translation, centre, box, has_box)
        x_out[i, 0] = x
        x_out[i, 1] = y
        x_out[i, 2] = z
        front_out[i] = front
        ok_out[i] = ok


@_compiled(parallel=False)
def expand_runs(start, length, out):
    """Runs of consecutive integers (from start[k], length[k] long), one after the other, into out:
    the texel rows of the tiles a view keeps (projection.TexelTiles.rows_in_field)."""
    k = 0
    for r in range(start.size):
        for i in range(length[r]):
            out[k] = start[r] + i
            k += 1


@_compiled(parallel=False)
def compact(ok, x, front, x_out, front_out, index_out):
    """The rows frame_pass kept, in order: their camera-frame points, fronts and indices; how many."""
    k = 0
    for i in range(ok.size):
        if ok[i]:
            x_out[k, 0] = x[i, 0]
            x_out[k, 1] = x[i, 1]
            x_out[k, 2] = x[i, 2]
            front_out[k] = front[i]
            index_out[k] = i
            k += 1
    return k


PICK_CHUNK = 1 << 15  # candidates per parallel step of pick


@_compiled
def seen_counts(code, counts):
    """How many candidates of each PICK_CHUNK are SEEN: pick's offsets."""
    for step in numba.prange(counts.size):
        k = 0
        for i in range(step * PICK_CHUNK, min(code.size, (step + 1) * PICK_CHUNK)):
            k += code[i] == SEEN
        counts[step] = k


@_compiled
def pick(code, at, rgb, cos, starts, rows_out, rgb_out, cos_out):
    """The SEEN candidates' texel rows (at), blends and cosines, in order, each PICK_CHUNK from its
    offset in starts (seen_counts' running sum) on: one pass where numpy's four fancy gathers take 5x
    the time, on every core."""
    for step in numba.prange(starts.size):
        k = starts[step]
        for i in range(step * PICK_CHUNK, min(code.size, (step + 1) * PICK_CHUNK)):
            if code[i] == SEEN:
                rows_out[k] = at[i]
                rgb_out[k, 0] = rgb[i, 0]
                rgb_out[k, 1] = rgb[i, 1]
                rgb_out[k, 2] = rgb[i, 2]
                cos_out[k] = cos[i]
                k += 1


@_compiled(parallel=False)
def decode(px, at, cos, cos_min, min_weight, seen, idx_out, value_out, weight_out, cos_out):
    """projection.decode_samples' passes in one: per sample point at[i] with pixel px[i] = (R, G, B),
    lit where B > 0 (marked in seen), grazing below cos_min, an edge where G < min_weight * B; the
    others used: their point, R / G, G / B and cosine written in order. Returns (lit, grazing,
    edge, used) counts."""
    lit = grazing = edge = k = 0
    for i in range(at.size):
        r, g, b = px[i, 0], px[i, 1], px[i, 2]
        if not b > 0.0:
            continue
        lit += 1
        seen[at[i]] = True
        if cos[i] < cos_min:
            grazing += 1
        elif g < min_weight * b:
            edge += 1
        else:
            idx_out[k] = at[i]
            value_out[k] = r / g
            weight_out[k] = g / b
            cos_out[k] = cos[i]
            k += 1
    return lit, grazing, edge, k


@_compiled(parallel=False, inline="always")
def _sample_one(i, u, v, x, y, z, front, both, width, height, smooth_jump, depth_tolerance, hidden, rgb, dist, cos):
    """sample_pass for one candidate (camera-frame point x, y, z at COLMAP pixel u, v): fills rgb[i],
    dist[i] and cos[i] where it lands on sensor data, and returns its code."""
    if not (0 <= u <= width and 0 <= v <= height):  # NaN (no projection) compares false
        return OUTSIDE
    stride = width + 2
    fx, fy = u + 0.5, v + 0.5  # padded grid: pixel k's centre at k + 1
    i0, j0 = np.floor(fx), np.floor(fy)
    ax, ay = fx - i0, fy - j0
    t00 = int(j0) * stride + int(i0)
    t10, t01, t11 = t00 + 1, t00 + stride, t00 + stride + 1
    w00, w10, w01, w11 = (1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay
    b = w00 * both[t00, 2] + w10 * both[t10, 2] + w01 * both[t01, 2] + w11 * both[t11, 2]
    if not b > 0:
        return OUTSIDE
    rgb[i, 0] = w00 * both[t00, 0] + w10 * both[t10, 0] + w01 * both[t01, 0] + w11 * both[t11, 0]
    rgb[i, 1] = w00 * both[t00, 1] + w10 * both[t10, 1] + w01 * both[t01, 1] + w11 * both[t11, 1]
    rgb[i, 2] = b
    d = np.sqrt(x * x + y * y + z * z)
    dist[i] = d
    cos[i] = front / d
    d00, d10, d01, d11 = both[t00, 3], both[t10, 3], both[t01, 3], both[t11, 3]
    lo = min(min(d00, d10), min(d01, d11))
    hi = max(max(d00, d10), max(d01, d11))
    if np.isfinite(hi) and hi - lo <= smooth_jump * lo:
        surface = w00 * d00 + w10 * d10 + w01 * d01 + w11 * d11
        if d <= surface * (1 + depth_tolerance):
            return SEEN
        if d > surface * (1 + hidden):
            return HIDDEN_BEHIND
    return ROUGH


@_compiled
def sample_pass(xy, x_cam, front, both, width, height, smooth_jump, depth_tolerance, hidden,
                rgb, dist, cos, code):
    """Per candidate at COLMAP pixel xy: the bilinear blend of the prepared image (both[:, :3], a
    1-pixel padded image of _with_depth) into rgb, its distance and incidence cosine, and code:
    OUTSIDE, SEEN, HIDDEN_BEHIND or ROUGH, from the depth map (both[:, 3]) at the same four taps,
    as projection.visible decides."""
    for i in numba.prange(xy.shape[0]):
        code[i] = _sample_one(i, xy[i, 0], xy[i, 1], x_cam[i, 0], x_cam[i, 1], x_cam[i, 2], front[i], both, width,
                              height, smooth_jump, depth_tolerance, hidden, rgb, dist, cos)


@_compiled(parallel=False, inline="always")
def _pixel(kind, c, x, y, z):
    """COLMAP's img_from_cam of a point ahead of the camera (z > 0) for the PERSPECTIVE and FISHEYE
    families, c their coefficients (projection.compiled_model)."""
    u, v = x / z, y / z
    if kind == FISHEYE:  # theta-scaled coordinates, then the polynomial in theta^2
        r = np.sqrt(u * u + v * v)
        if r > EPS:
            scale = np.arctan(r) / r
            u, v = u * scale, v * scale
        t2 = u * u + v * v
        radial = t2 * (c[4] + t2 * (c[5] + t2 * (c[6] + t2 * c[7])))
        xd, yd = u + u * radial, v + v * radial
    else:
        u2, v2, uv = u * u, v * v, u * v
        r2 = u2 + v2
        r4 = r2 * r2
        r6 = r4 * r2
        radial = (1.0 + c[4] * r2 + c[5] * r4 + c[8] * r6) / (1.0 + c[9] * r2 + c[10] * r4 + c[11] * r6)
        xd = u * radial + 2.0 * c[6] * uv + c[7] * (r2 + 2.0 * u2)
        yd = v * radial + 2.0 * c[7] * uv + c[6] * (r2 + 2.0 * v2)
    return c[0] * xd + c[2], c[1] * yd + c[3]


@_compiled
def pixels_pass(kind, c, points, out):
    """_pixel over camera-frame points (N, 3) into out (N, 2), NaN where z <= 0: what the tests hold
    to pycolmap."""
    for i in numba.prange(points.shape[0]):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        if z > 0:
            out[i, 0], out[i, 1] = _pixel(kind, c, x, y, z)
        else:
            out[i, 0] = out[i, 1] = np.nan


@_compiled
def project_pass(texels, rows, rotation, translation, centre, box, has_box, kind, c, both, width, height,
                 smooth_jump, depth_tolerance, hidden, rgb, dist, cos, code):
    """frame_pass, the camera model (_pixel) and sample_pass in one loop over the rows: code (and
    rgb, dist, cos where it lands on sensor data) per row, OUTSIDE for a row the camera does not
    face, has behind it or outside the field's box."""
    for i in numba.prange(rows.size):
        x, y, z, front, ok = _in_front(texels, rows[i], rotation, translation, centre, box, has_box)
        if not ok:
            code[i] = OUTSIDE
            continue
        u, v = _pixel(kind, c, x, y, z)
        code[i] = _sample_one(i, u, v, x, y, z, front, both, width, height, smooth_jump, depth_tolerance, hidden,
                              rgb, dist, cos)


@_compiled
def accumulate(idx, v, w, c, robust_min_weight, count, sum_w, sum_wv, sum_wv2, sum_wc, sum_wcv, best_cos,
               vmin, vmax, robust):
    """Fusion.add's accumulators for one view's samples (idx distinct texels, so the loop's
    iterations never share one): the same sums in the same order as its numpy passes; robust says
    which samples the median, min and max take."""
    for i in numba.prange(idx.size):
        weight = w[i]
        if not weight > 0:
            robust[i] = False
            continue
        t, value, cosine = idx[i], v[i], c[i]
        count[t] += 1
        sum_w[t] += weight
        sum_wv[t] += weight * value
        sum_wv2[t] += weight * value * value
        sum_wc[t] += weight * cosine
        sum_wcv[t] += weight * cosine * value
        best_cos[t] = max(best_cos[t], np.float32(cosine))
        robust[i] = weight >= robust_min_weight
        if robust[i]:
            vmin[t] = min(vmin[t], np.float32(value))
            vmax[t] = max(vmax[t], np.float32(value))


@_compiled
def push_values(idx, v, robust, robust_count, blocks, exact, full_slot, chunk_deepest):
    """Fusion.add's median part for one view: each robust value v[i] of texel idx[i] goes into the
    texel's next slot (robust_count[idx[i]]) of the (slots, texels) blocks, as float32, while it
    has fewer than `exact`; for the others full_slot[i] is the count they had (the reservoir's;
    -1 for every sample written or not robust). Every robust sample counts in robust_count.
    chunk_deepest (one per chunk of the samples, run in parallel) gets each chunk's deepest slot
    count written, 0 for none. idx holds distinct texels (a view samples a texel once), so no two
    iterations touch one texel and the result is the serial loop's in any order. blocks: a tuple
    of equal blocks, one specialisation per count of blocks."""
    rows = blocks[0].shape[0]
    n = idx.size
    chunks = chunk_deepest.size
    for c in numba.prange(chunks):
        deepest = 0
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            full_slot[i] = -1
            if not robust[i]:
                continue
            t = idx[i]
            slot = robust_count[t]
            if slot < exact:
                blocks[slot // rows][slot % rows, t] = np.float32(v[i])
                deepest = max(deepest, slot + 1)
            else:
                full_slot[i] = slot
            robust_count[t] = slot + 1
        chunk_deepest[c] = deepest


@_compiled(parallel=False, inline="always")
def _cell_of(q, origin, h, n):
    return min(max(int(np.floor((q - origin) / h)), 0), n - 1)


@_compiled
def nearest_set(query, points, point_set, rank, origin, h, dims, cell_start, out):
    """Per query point (N, 3), the set (point_set) of the nearest of the points (M, 3), the set of
    the lowest rank on a tie (rank: each point's place in the caller's order, so that the answer is
    brute force's first nearest): anomalies' nearest hot spot, on every core. The points are
    binned in a grid (cells of size h from origin, dims cells along x, y, z; the points sorted by
    cell, cell_start[c] the first of cell c): each query searches the shells of cells around its
    own, outwards, until no point beyond the shells searched can be nearer than the best found.
    (Brute force over every pair took 141 s of a 4096^2 twin's outputs on the real survey.)"""
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in numba.prange(query.shape[0]):
        qx, qy, qz = query[i, 0], query[i, 1], query[i, 2]
        cx, cy, cz = _cell_of(qx, origin[0], h, nx), _cell_of(qy, origin[1], h, ny), _cell_of(qz, origin[2], h, nz)
        best = np.inf
        best_rank = -1
        at = 0
        r = 0
        while True:
            for ix in range(max(cx - r, 0), min(cx + r, nx - 1) + 1):
                for iy in range(max(cy - r, 0), min(cy + r, ny - 1) + 1):
                    for iz in range(max(cz - r, 0), min(cz + r, nz - 1) + 1):
                        if max(abs(ix - cx), abs(iy - cy), abs(iz - cz)) != r:
                            continue  # inside the shell: searched already
                        cell = (ix * ny + iy) * nz + iz
                        for j in range(cell_start[cell], cell_start[cell + 1]):
                            dx, dy, dz = points[j, 0] - qx, points[j, 1] - qy, points[j, 2] - qz
                            d = dx * dx + dy * dy + dz * dz
                            if d < best or (d == best and rank[j] < best_rank):
                                best, best_rank, at = d, rank[j], point_set[j]
            # how near a point outside the cells searched can be: the cube's nearest open face
            margin = np.inf
            if cx - r > 0:
                margin = min(margin, qx - (origin[0] + (cx - r) * h))
            if cx + r < nx - 1:
                margin = min(margin, origin[0] + (cx + r + 1) * h - qx)
            if cy - r > 0:
                margin = min(margin, qy - (origin[1] + (cy - r) * h))
            if cy + r < ny - 1:
                margin = min(margin, origin[1] + (cy + r + 1) * h - qy)
            if cz - r > 0:
                margin = min(margin, qz - (origin[2] + (cz - r) * h))
            if cz + r < nz - 1:
                margin = min(margin, origin[2] + (cz + r + 1) * h - qz)
            # every cell searched, or none left that could hold a nearer point (or an equal one:
            # strictly, with room for the rounding of the squared distances)
            if margin == np.inf or best < margin * margin * (1.0 - 1e-9):
                break
            r += 1
        out[i] = at


@_compiled
def differences_to_others(value, offsets, view, a, group_start, others_a, position, out):
    """harmonise.OffsetSolver.solve's differences, in one pass over texel groups (the samples are
    ordered by texel; group_start: each texel's first sample, and the count at the end): each
    sample's offset-corrected value less the weighted mean of the other samples of its texel, put
    at position[i] (the samples ordered by view). The same sums in the same order as its numpy
    passes (np.bincount adds a group's samples in order); NaN where no other sample weighs."""
    for g in numba.prange(group_start.size - 1):
        lo, hi = group_start[g], group_start[g + 1]
        total = 0.0
        for i in range(lo, hi):
            total += a[i] * (value[i] - offsets[view[i]])
        for i in range(lo, hi):
            corrected = value[i] - offsets[view[i]]
            if others_a[i] > 0:
                out[position[i]] = corrected - (total - a[i] * corrected) / others_a[i]
            else:
                out[position[i]] = np.nan


@_compiled
def segment_medians(d, use, bounds, ends, out):
    """The median of d[bounds[k]:ends[k]] where use holds and d is finite, per k (NaN for none):
    each view's step in OffsetSolver.solve, np.median's value."""
    for k in numba.prange(bounds.size):
        lo, hi = bounds[k], ends[k]
        buf = np.empty(hi - lo)
        n = 0
        for i in range(lo, hi):
            if use[i] and np.isfinite(d[i]):
                buf[n] = d[i]
                n += 1
        out[k] = np.median(buf[:n]) if n else np.nan


@_compiled(parallel=False)
def normal_pairs(group_start, view, a, scaled, m):
    """harmonise._normal_matrix's sum over the sample pairs of each texel (itself included):
    m[view[i], view[j]] += a[i] * scaled[j], pair by pair in the order its numpy passes add them;
    serial: the pairs of two texels may add to the same cell."""
    for g in range(group_start.size - 1):
        lo, hi = group_start[g], group_start[g + 1]
        for i in range(lo, hi):
            for j in range(lo, hi):
                m[view[i], view[j]] += a[i] * scaled[j]


MEDIAN_COLUMNS = 1024  # columns per parallel step of median_columns (one sort buffer each)


@_compiled
def median_columns(values, held, out):
    """Per column j of values (slots, texels): the median of its first held[j] slots, NaN ones
    left out (numpy's nanmedian: the mean of the two middle values for an even count, in float32),
    NaN where none is left. Each column is sorted by insertion: it holds at most
    fusion.MEDIAN_EXACT_VIEWS values, where insertion beats any general sort."""
    n = held.size
    for step in numba.prange((n + MEDIAN_COLUMNS - 1) // MEDIAN_COLUMNS):
        buf = np.empty(max(values.shape[0], 1), np.float32)
        for j in range(step * MEDIAN_COLUMNS, min(n, (step + 1) * MEDIAN_COLUMNS)):
            c = 0
            for k in range(held[j]):
                x = values[k, j]
                if x != x:  # NaN
                    continue
                m = c - 1
                while m >= 0 and buf[m] > x:
                    buf[m + 1] = buf[m]
                    m -= 1
                buf[m + 1] = x
                c += 1
            if c == 0:
                out[j] = np.nan
            elif c % 2:
                out[j] = buf[c // 2]
            else:
                out[j] = (buf[c // 2 - 1] + buf[c // 2]) / np.float32(2)


# Cycles' bake samples texel (x, y) at this point of it (Blender's RE_bake_pixels_populate moves
# the UVs by -(0.5 + 0.001, 0.5 + 0.002) texels before its scan conversion): off the centre by a
# hair, so that a centre on a UV edge aligned with the texel grid falls on one side of it
BAKE_SAMPLE_X = 0.501
BAKE_SAMPLE_Y = 0.502


@_compiled(parallel=False)
def rasterise_uv(uv, resolution, tri_out):
    """Per texel (Blender row order, row 0 at v = 0), the last of the UV triangles uv (m, 3, 2), in
    texels, whose closed interior holds its sample point (x + BAKE_SAMPLE_X, y + BAKE_SAMPLE_Y):
    tri_out (resolution * resolution,) int32, left as it was (-1) where none does. The last one,
    as Cycles' bake writes a texel again for each triangle that covers it; degenerate triangles
    cover nothing. Serial: overlapping UVs make the writes of two triangles meet."""
    for t in range(uv.shape[0]):
        ax, ay = uv[t, 0, 0], uv[t, 0, 1]
        bx, by = uv[t, 1, 0], uv[t, 1, 1]
        cx, cy = uv[t, 2, 0], uv[t, 2, 1]
        area = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        if area == 0.0 or not np.isfinite(area):
            continue
        x0 = max(int(np.ceil(min(ax, min(bx, cx)) - BAKE_SAMPLE_X)), 0)
        x1 = min(int(np.floor(max(ax, max(bx, cx)) - BAKE_SAMPLE_X)), resolution - 1)
        y0 = max(int(np.ceil(min(ay, min(by, cy)) - BAKE_SAMPLE_Y)), 0)
        y1 = min(int(np.floor(max(ay, max(by, cy)) - BAKE_SAMPLE_Y)), resolution - 1)
        for y in range(y0, y1 + 1):
            py = y + BAKE_SAMPLE_Y
            for x in range(x0, x1 + 1):
                px = x + BAKE_SAMPLE_X
                w0 = (bx - px) * (cy - py) - (cx - px) * (by - py)  # twice the area opposite a, signed
                w1 = (cx - px) * (ay - py) - (ax - px) * (cy - py)
                w2 = (ax - px) * (by - py) - (bx - px) * (ay - py)
                if area > 0.0:
                    inside = w0 >= 0.0 and w1 >= 0.0 and w2 >= 0.0
                else:
                    inside = w0 <= 0.0 and w1 <= 0.0 and w2 <= 0.0
                if inside:
                    tri_out[y * resolution + x] = t


@_compiled
def interpolate_texels(covered, tri, uv, resolution, corners, flat_normal, smooth, positions_out, normals_out):
    """Each covered texel's world position and unit normal at its sample point, from the barycentric
    coordinates of that point in its UV triangle tri[i]: the position interpolated between the
    corners' positions (corners[t, k, 0:3]), the normal between their normals (corners[t, k, 3:6])
    and renormalised where the triangle is smooth, its flat_normal where not: what Cycles' bake
    evaluates at the same barycentric coordinates."""
    for i in numba.prange(covered.size):
        t = tri[i]
        px = covered[i] % resolution + BAKE_SAMPLE_X
        py = covered[i] // resolution + BAKE_SAMPLE_Y
        ax, ay = uv[t, 0, 0], uv[t, 0, 1]
        bx, by = uv[t, 1, 0], uv[t, 1, 1]
        cx, cy = uv[t, 2, 0], uv[t, 2, 1]
        area = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        w0 = ((bx - px) * (cy - py) - (cx - px) * (by - py)) / area
        w1 = ((cx - px) * (ay - py) - (ax - px) * (cy - py)) / area
        w2 = 1.0 - w0 - w1
        for k in range(3):
            positions_out[i, k] = w0 * corners[t, 0, k] + w1 * corners[t, 1, k] + w2 * corners[t, 2, k]
        if smooth[t]:
            nx = w0 * corners[t, 0, 3] + w1 * corners[t, 1, 3] + w2 * corners[t, 2, 3]
            ny = w0 * corners[t, 0, 4] + w1 * corners[t, 1, 4] + w2 * corners[t, 2, 4]
            nz = w0 * corners[t, 0, 5] + w1 * corners[t, 1, 5] + w2 * corners[t, 2, 5]
        else:
            nx, ny, nz = flat_normal[t, 0], flat_normal[t, 1], flat_normal[t, 2]
        length = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-12)
        normals_out[i, 0] = nx / length
        normals_out[i, 1] = ny / length
        normals_out[i, 2] = nz / length


@_compiled
def near_other_cells(sorted_keys, sorted_labels, deltas, flagged_out):
    """voxels.near_other_label's cell pass on samples sorted by cell key: flagged_out[k] (sample k
    in that order) is True where its cell, or a cell whose key is its own plus one of `deltas`
    (the 26 neighbours), holds a label other than its own. A cell's neighbour keys, taken over
    the sorted cells, are sorted too, so each neighbour is one linear merge over the cells instead
    of a binary search per cell (numpy's searchsorted: 4.5 of a 2048^2 facade's 9.3 s); the cells
    are split into blocks merged in parallel, each block's merge starting where its first cell's
    neighbour would be."""
    n = sorted_keys.size
    cells = np.empty(n, np.int64)
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    cell_of = np.empty(n, np.int64)
    m = -1
    for k in range(n):
        if m < 0 or sorted_keys[k] != cells[m]:
            m += 1
            cells[m] = sorted_keys[k]
            lo[m] = sorted_labels[k]
            hi[m] = sorted_labels[k]
        else:
            lo[m] = min(lo[m], sorted_labels[k])
            hi[m] = max(hi[m], sorted_labels[k])
        cell_of[k] = m
    m += 1
    cells = cells[:m]
    flagged = np.empty(m, np.bool_)
    blocks = max(1, min(m // 4096, 64))
    for b in numba.prange(blocks):
        first, last = b * m // blocks, (b + 1) * m // blocks
        for i in range(first, last):
            flagged[i] = lo[i] != hi[i]  # a cell holding two labels is a boundary for both
        for d in deltas:
            j = np.searchsorted(cells, cells[first] + d)
            for i in range(first, last):
                if flagged[i]:
                    continue
                q = cells[i] + d
                while j < m and cells[j] < q:
                    j += 1
                if j < m and cells[j] == q and (lo[j] != lo[i] or hi[j] != lo[i]):
                    flagged[i] = True
    for k in numba.prange(n):
        flagged_out[k] = flagged[cell_of[k]]


@_compiled(parallel=False, inline="always")
def _texel_step(positions, t, ahead, behind):
    """statistics._difference at one texel along one texture axis, from its neighbours' slots
    (-1: no texel there): the central difference inside a chart, the shorter one-sided one across
    a seam or a crease, NaN where neither neighbour is covered."""
    nan = np.nan
    fx = fy = fz = bx = by = bz = nan
    nf = nb = nan
    if ahead >= 0:
        fx, fy, fz = (positions[ahead, 0] - positions[t, 0], positions[ahead, 1] - positions[t, 1],
                      positions[ahead, 2] - positions[t, 2])
        nf = np.sqrt(fx * fx + fy * fy + fz * fz)
    if behind >= 0:
        bx, by, bz = (positions[t, 0] - positions[behind, 0], positions[t, 1] - positions[behind, 1],
                      positions[t, 2] - positions[behind, 2])
        nb = np.sqrt(bx * bx + by * by + bz * bz)
    if ahead >= 0 and behind >= 0 and max(nf, nb) <= 2.0 * min(nf, nb):
        return 0.5 * (fx + bx), 0.5 * (fy + by), 0.5 * (fz + bz)
    if ahead < 0 or (behind >= 0 and nb < nf):
        return bx, by, bz
    return fx, fy, fz


@_compiled
def texel_areas(covered, resolution, slot, positions, out):
    """statistics.texel_area_m2 on the covered texels alone: each one's |du x dv| from its four
    neighbours' positions (slot: the flat texture's index into positions, -1 where not covered),
    without the four texture-sized float64 grids the numpy passes make (100 MB each at 2048^2)."""
    for t in numba.prange(covered.size):
        r = covered[t] // resolution
        c = covered[t] % resolution
        right = slot[covered[t] + 1] if c + 1 < resolution else -1
        left = slot[covered[t] - 1] if c > 0 else -1
        up = slot[covered[t] + resolution] if r + 1 < resolution else -1
        down = slot[covered[t] - resolution] if r > 0 else -1
        ux, uy, uz = _texel_step(positions, t, right, left)
        vx, vy, vz = _texel_step(positions, t, up, down)
        cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        out[t] = np.sqrt(cx * cx + cy * cy + cz * cz)


@_compiled(parallel=False, inline="always")
def _jumpy(d1, d2, jump):
    """edge_weights.discontinuities' test of two neighbouring depths: a hit next to a miss, or
    depths more than `jump` of the nearer apart (two misses are no jump)."""
    if np.isinf(d1) != np.isinf(d2):
        return True
    return abs(d1 - d2) > jump * min(d1, d2)


@_compiled(parallel=False, inline="always")
def _label_change(a, b):
    return a != b and a >= 0 and b >= 0


@_compiled(parallel=False, inline="always")
def _depth_edge(depth, r, c, jump):
    """Whether pixel (r, c) has a depth jump (_jumpy) to one of its four neighbours."""
    h, w = depth.shape
    d = depth[r, c]
    return (r > 0 and _jumpy(d, depth[r - 1, c], jump)) or (r < h - 1 and _jumpy(d, depth[r + 1, c], jump)) \
        or (c > 0 and _jumpy(d, depth[r, c - 1], jump)) or (c < w - 1 and _jumpy(d, depth[r, c + 1], jump))


@_compiled(parallel=False, inline="always")
def _label_edge(labels, r, c):
    """Whether pixel (r, c)'s label differs from one of its four neighbours' (both >= 0)."""
    h, w = labels.shape
    a = labels[r, c]
    return (r > 0 and _label_change(a, labels[r - 1, c])) or (r < h - 1 and _label_change(a, labels[r + 1, c])) \
        or (c > 0 and _label_change(a, labels[r, c - 1])) or (c < w - 1 and _label_change(a, labels[r, c + 1]))


@_compiled
def label_edges(labels, out):
    """edge_weights.label_changes in one pass over a view's pixels: out is True on a pixel whose
    label differs from a neighbour's (both >= 0); what a view without depth margins still needs."""
    h, w = labels.shape
    for r in numba.prange(h):
        for c in range(w):
            out[r, c] = _label_edge(labels, r, c)


@_compiled
def edge_ramp(depth, labels, jump, use_labels, label_zero, margin, reach, row_gap, label_edge, out):
    """edge_weights' depth-edge weights in two passes over a view's pixels, for margin > 0: out =
    smoothstep((d - margin) / margin) in float32, d a pixel centre's distance to the nearest
    pixel with a depth jump to one of its four neighbours (_depth_edge) or to the frame's border,
    and 0 where the depth is a miss (inf); label_edge as label_edges makes it (where use_labels),
    and with label_zero the weight 0 on it as well.

    Written here rather than OpenCV's exact distance transform over the whole frame (3.4 ms of a
    640 x 512 view, beside 2.5 ms for the edge pass and a third pass for the ramp) because the
    ramp needs d only up to 2 * margin: the distance is exact up to reach (>= 2 * margin), as the
    separable transform makes it (the squared distance is the least of dy^2 + g^2 over the rows
    dy away, g the distance along that row to its nearest edge pixel), looking only reach rows up
    and down; any d beyond reach gives weight 1 either way. row_gap: (H, W) int32 scratch."""
    h, w = depth.shape
    far = reach + 1  # a row's distance at least this far counts as none
    for r in numba.prange(h):
        last = -far
        for c in range(w):
            if _depth_edge(depth, r, c, jump):
                last = c
            row_gap[r, c] = min(c - last, far)
            if use_labels:
                label_edge[r, c] = _label_edge(labels, r, c)
        following = w - 1 + far
        for c in range(w - 1, -1, -1):
            if row_gap[r, c] == 0:
                following = c
            row_gap[r, c] = min(row_gap[r, c], following - c)
    zero, one, two, three, half = np.float32(0.0), np.float32(1.0), np.float32(2.0), np.float32(3.0), np.float32(0.5)
    within = reach * reach  # a row's none (far) gives more than this, as any row beyond reach would
    for r in numba.prange(h):
        best = np.full(w, within + 1, np.int32)
        for q in range(max(r - reach, 0), min(r + reach, h - 1) + 1):  # row by row: a loop the compiler vectorises
            dy2 = np.int32((q - r) * (q - r))
            for c in range(w):
                best[c] = min(best[c], dy2 + row_gap[q, c] * row_gap[q, c])
        to_rows = min(np.float32(r) + half, np.float32(h - r) - half)
        for c in range(w):
            dist = min(to_rows, np.float32(c) + half, np.float32(w - c) - half)
            if best[c] <= within:
                dist = min(dist, np.sqrt(np.float32(best[c])))
            x = min(max((dist - margin) / margin, zero), one)
            gone = np.isinf(depth[r, c]) or (label_zero and label_edge[r, c])
            out[r, c] = zero if gone else x * x * (three - two * x)


@_compiled
def pad_with_depth(prepared, depth, out):
    """projection._with_depth in one pass: out ((H + 2) * (W + 2), 4) holds the prepared image's
    R, G, B (prepared: (H, W, 3), any strides, such as a view of Blender's rows bottom-up) padded
    with 0 and the depth map padded with inf, a pixel's four values side by side."""
    h, w = depth.shape
    stride = w + 2
    for r in numba.prange(h + 2):
        for c in range(stride):
            i = r * stride + c
            if r == 0 or r == h + 1 or c == 0 or c == w + 1:
                out[i, 0] = out[i, 1] = out[i, 2] = 0.0
                out[i, 3] = np.inf
            else:
                out[i, 0] = prepared[r - 1, c - 1, 0]
                out[i, 1] = prepared[r - 1, c - 1, 1]
                out[i, 2] = prepared[r - 1, c - 1, 2]
                out[i, 3] = depth[r - 1, c - 1]


@_compiled
def prepared_rgba(values, weights, out):
    """projection.prepared_rgba in one pass: out (H, W, 4) float32, rows bottom-up (Blender's
    order), R = value * w, G = w, B = 1 where the value is finite (0 elsewhere, R and G too),
    A = the value there; the product in the values' own precision, as numpy's passes make it."""
    h, w = values.shape
    zero = np.float32(0.0)
    for r in numba.prange(h):
        o = h - 1 - r
        for c in range(w):
            v = values[r, c]
            if np.isfinite(v):
                wt = np.float32(weights[r, c])
                out[o, c, 0] = v * wt
                out[o, c, 1] = wt
                out[o, c, 2] = np.float32(1.0)
                out[o, c, 3] = v
            else:
                out[o, c, 0] = out[o, c, 1] = out[o, c, 2] = out[o, c, 3] = zero


@_compiled(parallel=False)
def _cell_span(low, high, lo, inv, n):
    """The cells [first, last] of a grid axis (n cells from lo, inv cells a unit) that the
    interval [low, high] touches (first > last: none); the ends may be infinite."""
    a = (low - lo) * inv
    b = (high - lo) * inv
    if b < 0.0 or a >= n:
        return 1, 0
    first = 0 if a <= 0.0 else int(np.floor(a))
    last = n - 1 if b >= n - 1 else int(np.floor(b))
    return first, last


@_compiled(parallel=False)
def _depth_band(faces, scratch, grid, cell_start, rays, pixel, row_lo, row_hi, slack, depth_out, tri_out):
    """depth_raster's pass over every triangle for the grid rows row_lo to row_hi."""
    lo_x, lo_y, inv_x, inv_y = grid[0], grid[1], grid[2], grid[3]
    nx, ny = int(grid[4]), int(grid[5])
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, x1, x2 = scratch[a, 0], scratch[b, 0], scratch[c, 0]
        y0, y1, y2 = scratch[a, 1], scratch[b, 1], scratch[c, 1]
        z0, z1, z2 = scratch[a, 2], scratch[b, 2], scratch[c, 2]
        # the gnomonic bounding box (x / z, y / z) of the triangle's part in front (z > 0): the
        # front corners', stretched to infinity along the image of each edge to a corner behind
        low_x = low_y = np.inf
        high_x = high_y = -np.inf
        front = 0
        for k in range(3):
            px, py, pz = (x0, y0, z0) if k == 0 else ((x1, y1, z1) if k == 1 else (x2, y2, z2))
            if pz <= 0.0:
                continue
            front += 1
            gx, gy = px / pz, py / pz
            low_x, high_x = min(low_x, gx), max(high_x, gx)
            low_y, high_y = min(low_y, gy), max(high_y, gy)
            for m in range(3):
                qx, qy, qz = (x0, y0, z0) if m == 0 else ((x1, y1, z1) if m == 1 else (x2, y2, z2))
                if qz > 0.0:
                    continue
                sx, sy = qx * pz - px * qz, qy * pz - py * qz  # d(x/z, y/z) along p -> q, towards z = 0
                if sx > 0.0:
                    high_x = np.inf
                elif sx < 0.0:
                    low_x = -np.inf
                if sy > 0.0:
                    high_y = np.inf
                elif sy < 0.0:
                    low_y = -np.inf
        if front == 0:
            continue
        # a pixel on the box's edge must stay in it after the divisions' rounding
        low_x -= slack * (1.0 + abs(low_x))
        high_x += slack * (1.0 + abs(high_x))
        low_y -= slack * (1.0 + abs(low_y))
        high_y += slack * (1.0 + abs(high_y))
        c_first, c_last = _cell_span(low_x, high_x, lo_x, inv_x, nx)
        r_first, r_last = _cell_span(low_y, high_y, lo_y, inv_y, ny)
        r_first, r_last = max(r_first, row_lo), min(r_last, row_hi)
        if c_first > c_last or r_first > r_last:
            continue
        # Moeller and Trumbore's test of a ray from the camera's centre (the origin) along d, its
        # per-triangle products taken once: with e1 = b - a, e2 = c - a, the ray's determinant is
        # d . (e2 x e1), u's numerator d . (a x e2), v's d . q with q = (-a) x e1, and t's e2 . q
        # (the same triple products, associated otherwise); the edges widened by `slack`
        # (barycentric) so that a ray through an edge two triangles share hits one of them. Every
        # pixel of the cells the box touches is tested (a test costs less than reading its
        # gnomonic point to cull it).
        e1x, e1y, e1z = x1 - x0, y1 - y0, z1 - z0
        e2x, e2y, e2z = x2 - x0, y2 - y0, z2 - z0
        nx_, ny_, nz_ = e2y * e1z - e2z * e1y, e2z * e1x - e2x * e1z, e2x * e1y - e2y * e1x
        ux_, uy_, uz_ = y0 * e2z - z0 * e2y, z0 * e2x - x0 * e2z, x0 * e2y - y0 * e2x
        qx, qy, qz = z0 * e1y - y0 * e1z, x0 * e1z - z0 * e1x, y0 * e1x - x0 * e1y
        tq = e2x * qx + e2y * qy + e2z * qz
        for r in range(r_first, r_last + 1):
            for k in range(cell_start[r * nx + c_first], cell_start[r * nx + c_last + 1]):
                dx, dy, dz = rays[k, 0], rays[k, 1], rays[k, 2]
                det = dx * nx_ + dy * ny_ + dz * nz_
                if det == 0.0:
                    continue
                inv = 1.0 / det
                u = (dx * ux_ + dy * uy_ + dz * uz_) * inv
                if u < -slack or u > 1.0 + slack:
                    continue
                v = (dx * qx + dy * qy + dz * qz) * inv
                if v < -slack or u + v > 1.0 + slack:
                    continue
                t = tq * inv
                p = pixel[k]
                if 0.0 < t < depth_out[p]:
                    depth_out[p] = t
                    tri_out[p] = f


@_compiled(parallel=False, inline="always")
def _to_camera(vertices, rotation, translation, i, scratch):
    x, y, z = vertices[i, 0], vertices[i, 1], vertices[i, 2]
    for k in range(3):
        scratch[i, k] = rotation[k, 0] * x + rotation[k, 1] * y + rotation[k, 2] * z + translation[k]


@_compiled
def depth_raster(vertices, faces, rotation, translation, grid, cell_start, rays, pixel, bands, slack,
                 scratch, depth_out, tri_out):
    """A view's depth map by triangles instead of by rays (edge_weights.PixelGrid says why): each
    triangle's pixels are those of the grid cells its gnomonic bounding box touches, and each of
    them gets the exact ray-triangle test; depth_out and tri_out (per pixel of the frame, filled
    with inf and -1 by the caller) take the nearest hit. grid: lo_x, lo_y, inv_x, inv_y, nx, ny;
    rays, pixel: the grid's pixels in cell order (their unit ray, their index in the frame);
    scratch: (>= len(vertices), 3) float64, the vertices in the camera frame. The bands of grid rows
    run in parallel, each over every triangle, so that no two threads write one pixel."""
    for i in numba.prange(vertices.shape[0]):
        _to_camera(vertices, rotation, translation, i, scratch)
    ny = int(grid[5])
    for band in numba.prange(bands):
        _depth_band(faces, scratch, grid, cell_start, rays, pixel, band * ny // bands,
                    (band + 1) * ny // bands - 1, slack, depth_out, tri_out)

