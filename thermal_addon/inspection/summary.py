"""From a baked texture to what an inspector reads: object temperatures, statistics, anomalies.

Pure numpy on per-texel arrays (positions, component ids, apparent temperature, views), shared by
the headless pipeline and the Components panel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..radiometry.probe_fit import correct_per_texel
from .anomalies import find_anomalies, texel_spacing_m
from .components import emissivity_per_texel
from .statistics import component_statistics, interior_mask, seen_ranks, texel_area_m2


@dataclass
class Inspection:
    temperature: np.ndarray  # object temperature per covered texel (emissivity applied where it can be)
    area: np.ndarray  # m^2 per covered texel
    statistics: dict
    anomalies: list
    emissivity: dict  # what the correction did, for the report
    boundary_margin_m: float
    extremes_min_views: int


def inspect(resolution, covered, positions, ids, apparent, views_count, components, boundary_margin_m=0.0,
            min_anomaly_area_m2=0.01, units="C", surface_m2=None, extremes_min_views=3,
            length_scale: float = 1.0, corrected=None) -> Inspection:
    """Emissivity correction per component (degrees C only), statistics and anomalies.

    surface_m2: {component id: exact surface area from the mesh faces}; length_scale: metres per
    unit of the positions (a georeferenced survey's scale; areas, margins and limits are metric);
    corrected: emissivity_corrected(ids, apparent, components, units) when it was made already."""
    area = texel_area_m2(resolution, covered, positions)
    return inspect_samples(positions, ids, apparent, area, views_count, components, boundary_margin_m,
                           min_anomaly_area_m2, units, surface_m2, extremes_min_views, length_scale, corrected)


def emissivity_corrected(ids, apparent, components, units: str) -> tuple[np.ndarray, dict]:
    """(object temperature per sample, float64: each component's emissivity applied where it has
    a reflected temperature; what the correction did, for the report). Only degrees C are
    corrected."""
    temperature = np.asarray(apparent, np.float64)
    emissivity = {"applied": False, "reason": "values are not degrees C" if units != "C" else ""}
    if units == "C" and components:
        e, refl = emissivity_per_texel(ids, components)
        needs = e < 1.0
        can = needs & np.isfinite(refl)
        temperature = correct_per_texel(temperature, e, refl)
        emissivity = {"applied": bool(can.any()), "formula": "T_obj = ((T_app^4 - (1 - e) T_refl^4) / e)^(1/4), K",
                      "texels_corrected": int(can.sum()), "texels_uncorrected_no_reflected": int((needs & ~can).sum()),
                      "reason": "" if can.any() or not needs.any() else
                      "no reflected temperature (set [components] reflected_c or [radiometry] air_temperature_c)"}
    return temperature, emissivity


def inspect_samples(positions, ids, apparent, area, views_count, components, boundary_margin_m=0.0,
                    min_anomaly_area_m2=0.01, units="C", surface_m2=None, extremes_min_views=3,
                    length_scale: float = 1.0, corrected=None) -> Inspection:
    """inspect() on any surface samples (texels, or a cloud's points) with the area each stands for
    (in units of the positions, squared). With length_scale (metres per unit) everything is done
    on the positions scaled to metres, and the anomalies' centroids are given back in the
    positions' own frame."""
    s = float(length_scale)
    positions = np.asarray(positions, np.float64) * s
    area = np.asarray(area, np.float64) * s * s
    if surface_m2 is not None:
        surface_m2 = {k: v * s * s for k, v in surface_m2.items()}
    temperature, emissivity = corrected if corrected is not None else emissivity_corrected(ids, apparent, components,
                                                                                            units)
    margin = boundary_margin_m or 0.5 * texel_spacing_m(area)
    interior = interior_mask(positions, ids, margin)
    ranks = seen_ranks(ids, temperature, area)
    stats = component_statistics(ids, temperature, area, views_count, components, interior, surface_m2,
                                 extremes_min_views, ranks)
    found = find_anomalies(positions, ids, temperature, area, components, min_area_m2=min_anomaly_area_m2,
                           ranks=ranks)
    if s != 1.0:
        for a in found:
            a.centroid = [float(c) / s for c in a.centroid]
    return Inspection(temperature, area, stats, found, emissivity, float(margin), int(extremes_min_views))
