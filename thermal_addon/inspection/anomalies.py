"""Anomalies: connected surface regions warmer or colder than their component allows.

Per component, a texel is anomalous when its temperature is above the component's median plus
warm_delta_c (or above warm_above_c when an absolute limit is set), or below the median minus
cold_delta_c (or below cold_below_c). Flagged texels are joined into regions in 3D (cells of
about two texels), so a region continues across UV seams and chart borders. A region holding
several distinct hot spots, each rising a further threshold above the limit (a thermal bridge
next to a leaking window), is split between them: each texel goes to the nearest spot.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from ..bake.voxels import connected_cells
from ..base.weighted import weighted_median


@dataclass
class Anomaly:
    name: str
    component: str
    kind: str  # warm | cold
    area_m2: float
    centroid: list
    peak_c: float
    peak_delta_c: float  # peak minus the component median
    reference_c: float  # the component median
    limit_c: float  # the temperature the region is beyond
    texels: int

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> Anomaly:
        """An anomaly from report.json's entry (which may carry more, such as centroid_crs)."""
        return Anomaly(**{f.name: d[f.name] for f in fields(Anomaly)})


def texel_spacing_m(area: np.ndarray) -> float:
    return float(np.sqrt(np.median(area))) if len(area) else 0.0


def find_anomalies(positions, ids, temperature, area, components, min_area_m2=0.01, cell_m=None,
                   ranks=None) -> list[Anomaly]:
    """Anomalies of every component, largest first within each component; ranks: each component's
    seen samples ranked (statistics.seen_ranks), when made already."""
    cell = cell_m or 2.0 * texel_spacing_m(area)
    found = []
    for comp in components:
        m = (ids == comp.id) & np.isfinite(temperature)
        if not m.any():
            continue
        t = temperature[m].astype(np.float64)
        median = weighted_median(t, area[m], None if ranks is None else ranks.get(comp.id))
        for kind, limit, step in _limits(comp, median):
            sign = 1.0 if kind == "warm" else -1.0
            beyond = sign * (t - limit) > 0
            if not beyond.any():
                continue
            idx = np.flatnonzero(m)[beyond]
            regions = _split_by_spots(positions[idx], sign * (temperature[idx] - limit), step, cell)
            for label in np.unique(regions):
                sel = idx[regions == label]
                a = area[sel]
                if a.sum() < min_area_m2:
                    continue
                peak_i = sel[np.argmax(sign * temperature[sel])]
                found.append(Anomaly(
                    name="", component=comp.name, kind=kind, area_m2=float(a.sum()),
                    centroid=list(np.average(positions[sel], axis=0, weights=a)),
                    peak_c=float(temperature[peak_i]), peak_delta_c=float(temperature[peak_i] - median),
                    reference_c=float(median), limit_c=float(limit), texels=int(sel.size)))
    found.sort(key=lambda a: (a.component, -a.area_m2))
    counts = {}
    for a in found:
        counts[a.component] = counts.get(a.component, 0) + 1
        a.name = f"{a.component} {a.kind} {counts[a.component]}"
        a.centroid = [float(v) for v in a.centroid]
    return found


def _limits(comp, median):
    """(kind, limit temperature, split step) for each active rule of a component."""
    out = []
    if comp.warm_above_c is not None:
        out.append(("warm", comp.warm_above_c, max(comp.warm_above_c - median, 1e-6)))
    elif comp.warm_delta_c is not None:
        out.append(("warm", median + comp.warm_delta_c, comp.warm_delta_c))
    if comp.cold_below_c is not None:
        out.append(("cold", comp.cold_below_c, max(median - comp.cold_below_c, 1e-6)))
    elif comp.cold_delta_c is not None:
        out.append(("cold", median - comp.cold_delta_c, comp.cold_delta_c))
    return out


def _split_by_spots(points, excess, step, cell):
    """Region label per flagged texel; regions with two or more spots (excess > step) are split."""
    labels = connected_cells(points, cell)
    strong = excess > step
    if not strong.any():
        return labels
    spots = np.full(len(points), -1)
    spots[strong] = connected_cells(points[strong], cell)
    out = labels * 0 - 1
    next_label = 0
    # each region's members from one sort (ascending within a region, as flatnonzero gives them):
    # a comparison of every texel per region made thousands of regions cost seconds
    order = np.argsort(labels, kind="stable")
    ranked = labels[order]
    starts = np.flatnonzero(np.r_[True, ranked[1:] != ranked[:-1]])
    for start, end in zip(starts, np.r_[starts[1:], len(order)]):
        members = order[start:end]
        ids = np.unique(spots[members][spots[members] >= 0])
        if len(ids) < 2:
            out[members] = next_label
            next_label += 1
            continue
        out[members] = next_label + _nearest_spot(points[members], points, spots, ids)
        next_label += len(ids)
    return out


def _nearest_spot(query, points, spots, ids, chunk=1024):
    """Index into ids of the spot nearest each query point (over a spot subsample; the first spot
    on a tie, which a texel grid makes common): compiled where numba is (kernels.nearest_set,
    a search of grid cells outwards from each query), else brute force in numpy passes (the real
    survey's regions make 670 million pairs at 1024^2, sixteen times that at 4096^2)."""
    from ..base.compiled import KERNEL_LOCK, compiled_kernels

    reps = []
    for k in ids:
        pts = points[spots == k]
        step = max(1, len(pts) // 2000)  # a subsample is enough to find the nearest spot
        reps.append((pts[::step], k))
    kernels = compiled_kernels()
    if kernels is not None:
        rep_points = np.concatenate([p for p, _ in reps]).astype(np.float64)
        rep_set = np.repeat(np.arange(len(reps)), [len(p) for p, _ in reps])
        origin, h, dims, key = _grid(np.asarray(query, np.float64), rep_points)
        order = np.argsort(key, kind="stable")
        cell_start = np.searchsorted(key[order], np.arange(int(np.prod(dims)) + 1)).astype(np.int64)
        best = np.empty(len(query), np.int64)
        with KERNEL_LOCK:
            kernels.nearest_set(np.ascontiguousarray(query, np.float64), np.ascontiguousarray(rep_points[order]),
                                rep_set[order], order.astype(np.int64), origin, h, dims, cell_start, best)
        return best
    best = np.zeros(len(query), np.int64)
    dist = np.full(len(query), np.inf)
    for j, (pts, _) in enumerate(reps):
        for s in range(0, len(query), chunk):
            q = query[s:s + chunk]
            # squared distances as the compiled loop sums them, so that both break ties alike
            diff = pts[None, :, :] - q[:, None, :]
            d = np.min(diff[..., 0] ** 2 + diff[..., 1] ** 2 + diff[..., 2] ** 2, axis=1)
            closer = d < dist[s:s + chunk]
            dist[s:s + chunk][closer] = d[closer]
            best[s:s + chunk][closer] = j
    return best


GRID_CELLS_PER_POINT = 0.25  # nearest_set's grid: about four points a cell, at most MAX_GRID_CELLS
MAX_GRID_CELLS = 1 << 22


def _grid(query, points):
    """(origin, cell size, cells along x, y, z, each point's cell) of a grid over the query and
    points' bounding box for kernels.nearest_set."""
    both = np.concatenate([query, points])
    origin = both.min(axis=0)
    extent = np.maximum(both.max(axis=0) - origin, 0.0)
    cells = max(1.0, min(GRID_CELLS_PER_POINT * len(points), MAX_GRID_CELLS))
    # the cell size that makes about `cells` cells over the box's occupied axes (a wall or a
    # roof is thin along one of them)
    h = float(extent.max()) or 1.0
    for _ in range(3):  # an axis thinner than a cell does not count
        used = extent[extent >= h] if np.any(extent >= h) else extent[extent > 0]
        h = float((np.prod(used) / cells) ** (1.0 / len(used))) if len(used) else 1.0
    dims = np.maximum(np.floor(extent / h).astype(np.int64) + 1, 1)
    while np.prod(dims) > MAX_GRID_CELLS:
        h *= 1.5
        dims = np.maximum(np.floor(extent / h).astype(np.int64) + 1, 1)
    ijk = np.minimum(np.floor((points - origin) / h).astype(np.int64), dims - 1)
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    return origin, h, dims, key
