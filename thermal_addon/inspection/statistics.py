"""Per-component statistics of a baked texture, weighted by true surface area.

Every covered texel has a world position (the POSITION bake), so its surface area follows from
finite differences of the positions along the texture's rows and columns; statistics weight each
texel by that area, never by texel counts (UV charts are not equal-area).

Min and max are taken over texels the survey cross-checked: in the component's interior and
fused from at least `extremes_min_views` views (3: the fewest where a median outvotes one bad
view). The bake already drops thermal pixels that straddle two components (edge_weights.py), but
the texels on the seam itself (their centres on the line where a reveal meets the wall) take
whichever side a view's pixels fall on; and a texel one view saw carries that pixel's noise
(over thousands of texels, its extremes are 3-4 sigma out). Texels touching another component
(within `margin_m`, by default half a texel spacing, in 3D cells) or seen by fewer views are left
out of min/max; `min_all_c`/`max_all_c` keep every seen texel.
"""

from __future__ import annotations

import numpy as np

from ..bake.voxels import near_other_label
from ..base.compiled import KERNEL_LOCK, compiled_kernels
from ..base.weighted import ranked, weighted_percentiles
from .components import UNTAGGED

PERCENTILES = (5, 50, 95)
HISTOGRAM_BINS = 32


def texel_area_m2(resolution: int, covered: np.ndarray, positions: np.ndarray, compiled=True) -> np.ndarray:
    """Surface area of each covered texel from finite differences of the baked positions: in one
    compiled loop over the covered texels (kernels.texel_areas) where numba runs, else by the numpy
    passes over the whole texture below (the same areas: tests/test_components.py)."""
    kernels = compiled_kernels() if compiled else None
    if kernels is not None:
        covered = np.asarray(covered, np.int64)
        slot = np.full(resolution * resolution, -1, np.int32)
        slot[covered] = np.arange(len(covered))
        area = np.empty(len(covered))
        positions = np.ascontiguousarray(positions, np.float64)
        with KERNEL_LOCK:  # a parallel loop: a bake runs the statistics on a thread of their own
            kernels.texel_areas(covered, resolution, slot, positions, area)
    else:
        grid = np.full((resolution, resolution, 3), np.nan)
        grid.reshape(-1, 3)[covered] = positions
        du = _difference(grid, axis=1)
        dv = _difference(grid, axis=0)
        area = np.linalg.norm(np.cross(du, dv), axis=2).reshape(-1)[covered]
    if not np.isfinite(area).any():
        return np.zeros(len(covered))
    return np.where(np.isfinite(area), area, np.nanmedian(area))


def _difference(grid, axis):
    fwd = np.diff(grid, axis=axis, append=np.nan)
    bwd = np.diff(grid, axis=axis, prepend=np.nan)
    nf, nb = np.linalg.norm(fwd, axis=2), np.linalg.norm(bwd, axis=2)
    # inside a chart the central difference (exact for a quadratic mapping); across a chart seam
    # or crease one side jumps, so take the shorter (same-chart) one there
    use_bwd = ~np.isfinite(nf) | (np.isfinite(nb) & (nb < nf))
    one_side = np.where(use_bwd[..., None], bwd, fwd)
    with np.errstate(invalid="ignore", divide="ignore"):
        smooth = np.isfinite(nf) & np.isfinite(nb) & (np.maximum(nf, nb) <= 2.0 * np.minimum(nf, nb))
    return np.where(smooth[..., None], 0.5 * (fwd + bwd), one_side)


def interior_mask(positions: np.ndarray, ids: np.ndarray, margin_m: float) -> np.ndarray:
    """True for texels farther than about margin_m from any texel of another component."""
    if margin_m <= 0:
        return np.ones(len(ids), bool)
    return ~near_other_label(positions, ids, margin_m)


def seen_ranks(ids: np.ndarray, temperature: np.ndarray, area: np.ndarray) -> dict:
    """{component id: base.weighted.ranked pair of its seen samples' temperatures (float64) and
    areas}: made once for the statistics' percentiles and the anomalies' medians (sorting every
    component twice was a third of the statistics' time on the facade at 2048^2)."""
    seen = np.isfinite(temperature)
    out = {}
    for cid in np.unique(ids[seen]).tolist():
        m = seen & (ids == cid)
        out[cid] = ranked(temperature[m].astype(np.float64), area[m])
    return out


def histogram(values: np.ndarray, weights: np.ndarray, bins: int = HISTOGRAM_BINS) -> dict:
    """Area (m^2) per temperature bin."""
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        hi = lo + 1e-3
    area, edges = np.histogram(values, bins=bins, range=(lo, hi), weights=weights)
    return {"edges_c": edges.tolist(), "area_m2": area.tolist()}


def component_statistics(ids, temperature, area, views_count, components, interior=None, surface_m2=None,
                         extremes_min_views=3, ranks=None) -> dict:
    """Statistics per component name (untagged texels under "untagged"); ranks: seen_ranks()'s,
    when made already.

    surface_m2 ({id: m^2}, the mesh's own face areas) gives each component's exact area; without
    it the texel areas are summed (which miscounts thin parts a few texels wide at chart borders).
    """
    ids = np.asarray(ids)
    interior = np.ones(len(ids), bool) if interior is None else interior
    names = {c.id: c.name for c in components}
    stats = {}
    for cid in sorted(set(np.unique(ids).tolist()) | set(names)):
        m = ids == cid
        name = names.get(cid, "untagged" if cid == UNTAGGED else f"component_{cid}")
        texel_total = float(area[m].sum())
        total = float(surface_m2.get(cid, texel_total)) if surface_m2 is not None else texel_total
        seen = m & np.isfinite(temperature)
        entry = {"id": int(cid), "area_m2": total, "texels": int(m.sum()), "texels_seen": int(seen.sum()),
                 "observed_fraction": float(area[seen].sum() / texel_total) if texel_total > 0 else 0.0}
        if seen.any():
            t, w = temperature[seen].astype(np.float64), area[seen]
            mean = float(np.average(t, weights=w))
            core = seen & interior & (views_count >= extremes_min_views)
            tc = temperature[core] if core.any() else t
            p = weighted_percentiles(t, w, PERCENTILES, None if ranks is None else ranks.get(cid))
            entry.update(
                mean_c=mean,
                std_c=float(np.sqrt(np.average((t - mean) ** 2, weights=w))),
                min_c=float(tc.min()), max_c=float(tc.max()),
                min_all_c=float(t.min()), max_all_c=float(t.max()),
                extremes_fraction=float(area[core].sum() / w.sum()),  # share of the seen area min/max come from
                **{f"p{q}_c": v for q, v in zip(PERCENTILES, p)},
                mean_views=float(np.average(views_count[seen], weights=w)),
                histogram=histogram(t, w),
            )
        stats[name] = entry
    return stats
