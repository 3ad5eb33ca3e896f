"""Fusion and harmonisation: numbers computed by hand."""

import numpy as np
import pytest

from thermal_twin.thermal_addon.fusion import MEDIAN_EXACT_VIEWS, Fusion
from thermal_twin.thermal_addon.harmonise import view_offsets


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

    import thermal_twin.thermal_addon.fusion as fusion
    from thermal_twin.thermal_addon.compiled import compiled_kernels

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


def test_smooth_drift_in_capture_time():
    """A warm-up drift climbing 4 C over 90 s (the issue's second flight) plus per-view scatter and
    one view with a bias of its own: the robust time model follows the drift, not the odd view,
    and is closer to the drift than the free offsets are."""
    from thermal_twin.thermal_addon.harmonise import capture_seconds, smooth_offsets

    rng = np.random.default_rng(4)
    stamps = [f"2025:01:17 11:{13 + (s // 60):02d}:{s % 60:02d}" for s in range(0, 92, 3)]
    t = capture_seconds(stamps)
    assert t[0] == 0 and t[-1] == 90
    drift = 4.0 * (1 - np.exp(-t / 60)) / (1 - np.exp(-1.5))  # warm-up: fast first, then levelling
    n = 3000
    truth = rng.uniform(10, 20, n)
    samples = []
    odd = 12
    for k, d in enumerate(drift):
        idx = rng.choice(n, 1500, replace=False)
        own = 2.5 if k == odd else rng.normal(0, 0.15)  # the odd view, and shot-to-shot scatter
        value = truth[idx] + d + own + rng.normal(0, 0.05, idx.size)
        samples.append((idx, value, np.ones(idx.size), np.ones(idx.size)))
    free = view_offsets(samples, n)
    smooth = smooth_offsets(free, t)
    rel = lambda o: o - np.median(o - drift) - drift  # noqa: E731 - error after removing the free level
    assert np.sqrt(np.mean(rel(smooth) ** 2)) < 0.15
    assert np.sqrt(np.mean(rel(smooth) ** 2)) < 0.6 * np.sqrt(np.mean(rel(free) ** 2))
    assert abs(rel(smooth)[odd]) < 0.3 < abs(rel(free)[odd])
    assert np.median(smooth) == 0


def test_robust_fit_solves_the_weighted_normal_equations():
    """IRLS: at its fixed point the coefficients solve A^T W (y - A c) = 0 for the final Tukey
    weights W (rows scaled by sqrt(w)); scaling rows by w would solve A^T W^2 r = 0 instead,
    which differs wherever a weight lies strictly between 0 and 1."""
    from thermal_twin.thermal_addon.harmonise import robust_fit

    rng = np.random.default_rng(11)
    x = np.linspace(-1, 1, 40)
    a = np.vander(x, 3)
    y = 0.3 * x**2 - 1.2 * x + 0.5 + rng.normal(0, 0.1, x.size)
    y[[5, 17, 30]] += (0.25, -0.3, 2.0)  # two moderate outliers (partial weights) and one far one
    coef, w = robust_fit(a, y, iterations=200)
    r = y - a @ coef
    assert np.sum((w > 0.05) & (w < 0.95)) >= 3 and w[30] == 0.0
    assert np.abs(a.T @ (w * r)).max() < 1e-6
    assert np.abs(a.T @ (w**2 * r)).max() > 1e-3  # the other equations really are other ones
    # and the weights are Tukey's of the final residuals (a fixed point)
    scale = 4.685 * 1.4826 * np.median(np.abs(r - np.median(r)))
    assert np.allclose(w, np.where(np.abs(r) < scale, (1 - (r / scale) ** 2) ** 2, 0.0), atol=1e-6)


def test_compiled_accumulation_equals_the_numpy_passes(monkeypatch):
    """kernels.accumulate (numba) against Fusion's numpy passes over views with weights of 0, NaN,
    below and above the robust threshold: every accumulator the same, bit for bit."""
    import thermal_twin.thermal_addon.fusion as fusion
    from thermal_twin.thermal_addon.compiled import compiled_kernels

    assert compiled_kernels() is not None
    rng = np.random.default_rng(7)
    views = []
    for _ in range(12):
        idx = np.sort(rng.choice(5000, 3000, replace=False))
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
