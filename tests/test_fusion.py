"""Fusion and harmonisation: numbers computed by hand."""

import numpy as np
import pytest

from thermal_twin.thermal_addon.bake.fusion import MEDIAN_EXACT_VIEWS, Fusion
from thermal_twin.thermal_addon.radiometry.offsets import view_offsets


def test_modes_by_hand():
    f = Fusion(3)
    # texel 0 seen by three views, texel 1 by one, texel 2 by none
    f.add([0, 1], [10.0, 5.0], [1.0, 1.0], [1.0, 0.5])
    f.add([0], [12.0], [1.0], [0.5])
    f.add([0], [20.0], [0.25], [1.0])
    mean = f.result("mean")
    assert mean.value[0] == pytest.approx((10 + 12 + 0.25 * 20) / 2.25)
    assert mean.count.tolist() == [3, 1, 0] and np.isnan(mean.value[2])
    weighted = f.result("weighted")
    assert weighted.value[0] == pytest.approx((10 * 1 + 12 * 0.5 + 20 * 0.25) / (1 + 0.5 + 0.25))
    # robust modes ignore the weight-0.25 sample
    assert f.result("median").value[0] == pytest.approx(11.0)
    assert f.result("min").value[0] == 10.0 and f.result("max").value[0] == 12.0
    assert f.result("min", min_views=2).value[1] != f.result("min", min_views=2).value[1]  # NaN below min_views
    assert f.best_cos[0] == 1.0


def test_median_exact_then_reservoir():
    n = MEDIAN_EXACT_VIEWS + 36
    f = Fusion(1, ("median",), seed=1)
    for k in range(n):
        f.add([0], [float(k)], [1.0], [1.0])
    assert f.stack.shape[1] == MEDIAN_EXACT_VIEWS
    # beyond 64 values the median is that of a uniform 64-sample: close to the true 49.5
    assert abs(f.result("median").value[0] - 49.5) < 12


def test_median_is_numpys_nanmedian(monkeypatch):
    """The median read from the stack's held slots (compiled, and numpy's sort without numba)
    against np.nanmedian of the same values: texels seen 0 to 70 times (odd and even counts, the
    reservoir beyond 64), a few NaN values, more texels than one MEDIAN_CHUNK."""
    import warnings

    import thermal_twin.thermal_addon.bake.fusion as fusion
    from thermal_twin.thermal_addon.base.compiled import compiled_kernels

    assert compiled_kernels() is not None
    rng = np.random.default_rng(3)
    n = fusion.MEDIAN_CHUNK + 5000
    f = Fusion(n, ("median",), seed=2)
    for _ in range(70):
        idx = np.sort(rng.choice(n - 100, int(rng.integers(10, n - 100)), replace=False))  # the last 100: never seen
        idx = np.union1d(idx, np.arange(1000))  # and the first 1000 in every view: the reservoir
        v = rng.normal(20, 3, idx.size)
        v[rng.random(idx.size) < 0.002] = np.nan
        f.add(idx, v, np.ones(idx.size), np.ones(idx.size))
    held = np.minimum(f.robust_count, MEDIAN_EXACT_VIEWS)
    assert held.min() == 0 and held.max() == MEDIAN_EXACT_VIEWS and (held % 2 == 0).any() and (held % 2 == 1).any()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: the texels no view saw
        truth = np.nanmedian(f.stack, axis=1)
    assert np.isnan(truth[-100:]).all() and np.isfinite(truth[:-100]).all()
    compiled = f.result("median").value
    monkeypatch.setattr(fusion, "compiled_kernels", lambda: None)
    plain = f.result("median").value
    # the same float32 values, sorted and the middle two averaged: exact
    assert np.array_equal(compiled, truth.astype(np.float32), equal_nan=True)
    assert np.array_equal(plain, truth.astype(np.float32), equal_nan=True)


def test_view_offsets_recover_drift():
    rng = np.random.default_rng(0)
    n = 5000
    truth = rng.uniform(10, 20, n)
    drift = np.array([0.0, 0.5, -0.3, 3.3, 0.1, -0.2])
    samples = []
    for d in drift:
        idx = rng.choice(n, 3000, replace=False)
        samples.append((idx, truth[idx] + d + rng.normal(0, 0.05, idx.size), np.ones(idx.size), np.ones(idx.size)))
    offsets = view_offsets(samples, n)
    # the offsets are relative (their median is pinned at 0): compare differences
    assert np.allclose(offsets - offsets[0], drift - drift[0], atol=0.02)


def test_compiled_offset_steps_equal_the_numpy_passes(monkeypatch):
    """OffsetSolver's steps through kernels.differences_to_others and segment_medians against its
    numpy passes: the same offsets, bit for bit, over views with NaN values, weights below the
    robust threshold, texels one estimated view sees alone and a view not estimated."""
    import thermal_twin.thermal_addon.radiometry.offsets as harmonise
    from thermal_twin.thermal_addon.base.compiled import compiled_kernels

    assert compiled_kernels() is not None
    rng = np.random.default_rng(5)
    n = 6000
    truth = rng.uniform(10, 20, n)
    samples = []
    for k, d in enumerate((0.0, 0.7, -0.4, 2.1, 0.3, -1.2, 0.9)):
        idx = np.sort(rng.choice(n if k < 6 else 400, 2500 if k < 6 else 60, replace=False))
        value = truth[idx] + d + rng.normal(0, 0.1, idx.size)
        value[rng.random(idx.size) < 0.01] = np.nan
        weight = rng.choice([0.2, 0.6, 1.0], idx.size)
        samples.append((idx, value, weight, np.ones(idx.size)))
    compiled = harmonise.view_offsets(samples, n)
    monkeypatch.setattr(harmonise, "compiled_kernels", lambda: None)
    plain = harmonise.view_offsets(samples, n)
    assert np.isnan(compiled[6]) and np.isfinite(compiled[:6]).all()
    assert np.array_equal(compiled, plain, equal_nan=True)


def test_view_offsets_use_only_the_texels_views_share():
    """Two views that overlap on a fifth of what each sees, 2 C apart: the texels each sees alone
    say nothing about the offset (a consensus with the sample's own view in it agreed with them
    exactly, and their zeros outvoted the overlap: 0 C apart). A third view that shares fewer than
    min_shared samples is not estimated (NaN)."""
    rng = np.random.default_rng(7)
    n = 2000
    truth = rng.uniform(10, 20, n)
    views = [np.arange(0, 1000), np.arange(800, 1800), np.r_[np.arange(1800, 2000), np.arange(0, 50)]]
    drift = (0.0, 2.0, -1.0)
    samples = [(i, truth[i] + d + rng.normal(0, 0.05, i.size), np.ones(i.size), np.ones(i.size))
               for i, d in zip(views, drift)]
    offsets = view_offsets(samples, n)
    assert offsets[1] - offsets[0] == pytest.approx(2.0, abs=0.02)
    assert np.isnan(offsets[2])  # 50 shared samples < min_shared = 100
    three = view_offsets(samples, n, min_shared=50)
    assert three[1] - three[0] == pytest.approx(2.0, abs=0.02)
    assert three[2] - three[0] == pytest.approx(-1.0, abs=0.05)


def test_view_offsets_reach_the_fixed_point_along_a_chain():
    """Forty views in a strip, each overlapping only its neighbours (a flight line), offsets a
    random walk: at the returned offsets every view's median difference to the other views' mean
    is 0 (the estimator's definition), reached in the passes given, with reflections (a tenth
    of one view's samples 8 C warm) not moving its offset."""
    rng = np.random.default_rng(3)
    n_views, step = 40, 500
    n = step * (n_views + 1)
    truth = rng.uniform(5, 25, n)
    drift = np.cumsum(rng.normal(0, 0.5, n_views))
    samples = []
    for k, d in enumerate(drift):
        idx = np.arange(k * step, k * step + 2 * step)
        value = truth[idx] + d + rng.normal(0, 0.05, idx.size)
        if k == 17:
            value[rng.choice(idx.size, idx.size // 10, replace=False)] += 8.0
        samples.append((idx, value, np.ones(idx.size), np.ones(idx.size)))
    offsets = view_offsets(samples, n)
    rel = (offsets - offsets[0]) - (drift - drift[0])
    assert np.abs(rel).max() < 0.05, rel
    # the fixed point: each view's median difference to the mean of the others' corrected values
    total = np.zeros(n)
    count = np.zeros(n)
    for (idx, value, _, _), o in zip(samples, offsets):
        total[idx] += value - o
        count[idx] += 1
    for (idx, value, _, _), o in zip(samples, offsets):
        shared = count[idx] > 1
        others = (total[idx] - (value - o))[shared] / (count[idx] - 1)[shared]
        assert abs(np.median((value - o)[shared] - others)) < 2e-3


def _sawtooth(t):
    """An uncooled core between shutter corrections: it falls 0.12 C per second and each
    correction, every 30 s, puts it back 3.6 C (the real DJI survey falls 3.4 C in 24 s)."""
    return 1.8 - 0.12 * (t % 30.0)


def test_smooth_offsets_follow_a_drift_with_shutter_resets():
    """harmonise = "smooth": every view that shares enough samples keeps its own offset; one that
    does not (here a view overlapping the others on 60 texels) takes the drift at its capture time,
    linear between the shots before and after it, where "offset" gives it the survey's level."""
    from thermal_twin.thermal_addon.radiometry.offsets import capture_seconds, fill_offsets

    rng = np.random.default_rng(4)
    stamps = [f"2025:01:17 11:{13 + (s // 60):02d}:{s % 60:02d}" for s in range(0, 92, 3)]
    t = capture_seconds(stamps)
    assert t[0] == 0 and t[-1] == 90
    drift = _sawtooth(t)
    n = 3000
    truth = rng.uniform(10, 20, n)
    lonely = 14  # at 42 s, between the shots at 39 and 45 s, on one ramp
    samples = []
    for k, d in enumerate(drift):
        idx = rng.choice(n, 60 if k == lonely else 1500, replace=False)
        value = truth[idx] + d + rng.normal(0, 0.05, idx.size)
        samples.append((idx, value, np.ones(idx.size), np.ones(idx.size)))
    free = view_offsets(samples, n)
    assert np.isnan(free[lonely]) and np.isfinite(np.delete(free, lonely)).all()
    assert np.nanmedian(free) == pytest.approx(0.0, abs=1e-9)
    level = np.nanmedian(free - drift)  # the offsets are relative: the truth on their level
    known = np.delete(np.arange(t.size), lonely)
    assert np.abs(free[known] - (drift[known] + level)).max() < 0.02
    smooth = fill_offsets("smooth", free, t)
    assert smooth[lonely] == pytest.approx(drift[lonely] + level, abs=0.03)
    assert np.array_equal(smooth[known], free[known])
    assert fill_offsets("offset", free)[lonely] == 0.0
    assert np.array_equal(fill_offsets("offset", free)[known], free[known])


def test_compiled_accumulation_equals_the_numpy_passes(monkeypatch):
    """kernels.accumulate and kernels.push_values (numba) against Fusion's numpy passes over views
    with weights of 0, NaN, below and above the robust threshold, and texels seen more often than
    the median keeps exactly (the reservoir): every accumulator and the median's stack the same,
    bit for bit."""
    import thermal_twin.thermal_addon.bake.fusion as fusion
    from thermal_twin.thermal_addon.base.compiled import compiled_kernels

    assert compiled_kernels() is not None
    rng = np.random.default_rng(7)
    views = []
    for k in range(300):
        idx = rng.choice(5000, 3000, replace=False)  # distinct texels, ascending in every other view
        idx = np.sort(idx) if k % 2 else idx
        w = rng.choice([0.0, np.nan, 0.3, 0.7, 1.0], idx.size)
        views.append((idx, rng.normal(20, 2, idx.size), w, rng.uniform(0.1, 1.0, idx.size)))
    fused = []
    for compiled in (True, False):
        if not compiled:
            monkeypatch.setattr(fusion, "compiled_kernels", lambda: None)
        f = Fusion(5000)
        for view in views:
            f.add(*view)
        fused.append(f)
    a, b = fused
    for name in ("count", "robust_count", "sum_w", "sum_wv", "sum_wv2", "sum_wc", "sum_wcv", "best_cos", "vmin",
                 "vmax"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.stack, b.stack, equal_nan=True)
    assert a.count.max() > 3 and (a.robust_count < a.count).any()
    assert (a.robust_count > MEDIAN_EXACT_VIEWS).any() and len(a.blocks) * fusion.MEDIAN_BLOCK == MEDIAN_EXACT_VIEWS
