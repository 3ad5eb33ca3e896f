"""The per-view loop every bake runs, once: each view from the cache or sampled, then fused,
handed to on_view and stored, with its timings.

The mesh bake (scene/bake.py: Cycles or the projection engine) and the point bake
(app/point_bake.py) differ only in how a view is sampled; they pass that as `sample`.
"""

from __future__ import annotations

import time

from .projection import ViewRecord


def stream_views(items, n_targets: int, fusion, sample, view_of=lambda item: item, cache=None, on_view=None,
                 timings: dict | None = None):
    """A generator over items (views, or (view, projector) pairs): yields (k, record) after view k
    is fused. sample(item) -> (record, (seen, idx, value, weight, cos), phases) samples a view not in
    the cache; phases are its seconds by phase ("bake_s", "readback_s", ...), added to timings.
    A cached view's time counts as fusion (it is read, not baked). Each record's seconds is its
    sampling and fusion time; a sampled view is stored in the cache after it is fused."""
    timings = {} if timings is None else timings
    for k, item in enumerate(items):
        view = view_of(item)
        t0 = time.perf_counter()
        hit = cache.load(view, n_targets) if cache is not None else None
        if hit is not None:
            rec, *samples = hit
            record, phases = ViewRecord(**{**rec, "cached": True}), {}
        else:
            record, samples, phases = sample(item)
        tf = time.perf_counter()
        seen, idx, value, weight, cos = samples
        fusion.add(idx, value, weight, cos)
        if on_view is not None:
            on_view(view, seen, idx, value, weight, cos)
        fused = time.perf_counter() - tf
        if hit is None:
            for name, seconds in phases.items():
                timings[name] = timings.get(name, 0.0) + seconds
            record.seconds = sum(phases.values()) + fused
            if cache is not None:
                cache.store(view, record, seen, idx, value, weight, cos)
            timings["fusion_s"] = timings.get("fusion_s", 0.0) + fused
        else:
            timings["fusion_s"] = timings.get("fusion_s", 0.0) + time.perf_counter() - t0
        yield k, record
