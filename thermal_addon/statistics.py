"""Per-component statistics of a baked texture, weighted by true surface area.

Every covered texel has a world position (the POSITION bake), so its surface area follows from
finite differences of the positions along the texture's rows and columns; statistics weight each
texel by that area, never by texel counts (UV charts are not equal-area).

Min and max are taken over the component's interior. The bake already drops thermal pixels that
straddle two components (edge_weights.py), but the texels on the seam itself (their centres on
the line where a reveal meets the wall) take whichever side a view's pixels fall on, and one
such texel sets a maximum. Texels touching another component (within `margin_m`, by default half
a texel spacing, in 3D cells) are left out of min/max; `min_all_c`/`max_all_c` keep every texel.
"""

from __future__ import annotations

import numpy as np

from .components import UNTAGGED
from .voxels import near_other_label

PERCENTILES = (5, 50, 95)
HISTOGRAM_BINS = 32


def texel_area_m2(resolution: int, covered: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Surface area of each covered texel from finite differences of the baked positions."""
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


def weighted_percentiles(values: np.ndarray, weights: np.ndarray, qs) -> list[float]:
    order = np.argsort(values)
    cw = np.cumsum(weights[order])
    cw /= cw[-1]
    return [float(values[order][min(np.searchsorted(cw, q / 100.0), len(values) - 1)]) for q in qs]


def histogram(values: np.ndarray, weights: np.ndarray, bins: int = HISTOGRAM_BINS) -> dict:
    """Area (m^2) per temperature bin."""
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        hi = lo + 1e-3
    area, edges = np.histogram(values, bins=bins, range=(lo, hi), weights=weights)
    return {"edges_c": edges.tolist(), "area_m2": area.tolist()}


def component_statistics(ids, temperature, area, views_count, components, interior=None) -> dict:
    """Statistics per component name (untagged texels under "untagged")."""
    ids = np.asarray(ids)
    interior = np.ones(len(ids), bool) if interior is None else interior
    names = {c.id: c.name for c in components}
    stats = {}
    for cid in sorted(set(np.unique(ids).tolist()) | set(names)):
        m = ids == cid
        name = names.get(cid, "untagged" if cid == UNTAGGED else f"component_{cid}")
        total = float(area[m].sum())
        seen = m & np.isfinite(temperature)
        entry = {"id": int(cid), "area_m2": total, "texels": int(m.sum()), "texels_seen": int(seen.sum()),
                 "observed_fraction": float(area[seen].sum() / total) if total > 0 else 0.0}
        if seen.any():
            t, w = temperature[seen].astype(np.float64), area[seen]
            mean = float(np.average(t, weights=w))
            core = seen & interior
            tc = temperature[core] if core.any() else t
            p = weighted_percentiles(t, w, PERCENTILES)
            entry.update(
                mean_c=mean,
                std_c=float(np.sqrt(np.average((t - mean) ** 2, weights=w))),
                min_c=float(tc.min()), max_c=float(tc.max()),
                min_all_c=float(t.min()), max_all_c=float(t.max()),
                interior_fraction=float(area[core].sum() / w.sum()),
                **{f"p{q}_c": v for q, v in zip(PERCENTILES, p)},
                mean_views=float(np.average(views_count[seen], weights=w)),
                histogram=histogram(t, w),
            )
        stats[name] = entry
    return stats
